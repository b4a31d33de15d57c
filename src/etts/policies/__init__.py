"""Policy adapters: reasoning VLAs behind the `ReasoningPolicy` protocol."""
