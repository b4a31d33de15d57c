"""VLM engines behind one interface (`base.VLMBackend`): transformers, vllm, openai."""
