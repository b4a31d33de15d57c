"""The E-TTS method: history buffer, scoring, selection, strategies and the TTSPolicy wrapper."""
