import numpy as np
import pytest
import torch

from etts.models.tiny import (
    QWEN_SPECIAL_TOKENS,
    TinyQwenVLProcessor,
    build_tiny_tokenizer,
    build_tiny_vlm,
    is_tiny_folder,
    load_tiny,
    save_tiny,
    tiny_config,
)
from tests.backends.helpers import image, tiny


def test_tokenizer_has_qwen_specials_and_single_token_answers():
    tok = build_tiny_tokenizer()
    for t in QWEN_SPECIAL_TOKENS:
        ids = tok.encode(t, add_special_tokens=False)
        assert len(ids) == 1 and tok.convert_ids_to_tokens(ids[0]) == t
    for w in ("yes", "Yes", "no", "No"):
        assert len(tok.encode(w, add_special_tokens=False)) == 1
    text = "pick up the bowl, then place it on the plate [12, 34]"
    assert tok.decode(tok.encode(text, add_special_tokens=False)) == text
    assert build_tiny_tokenizer().get_vocab() == tok.get_vocab()  # deterministic


def test_chat_template_is_qwen_layout():
    _, proc = tiny()
    msgs = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "hi"}]}]
    text = proc.apply_chat_template(msgs, add_generation_prompt=True, tokenize=False)
    assert text == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n"
        "<|vision_start|><|image_pad|><|vision_end|>hi<|im_end|>\n<|im_start|>assistant\n"
    )


def test_model_is_a_real_qwen25vl_with_requested_width():
    model, proc = tiny()
    assert type(model).__name__ == "Qwen2_5_VLForConditionalGeneration"
    assert model.config.text_config.hidden_size == 32
    # 256 spare embedding rows past the tokenizer for action-bin tokens
    assert model.get_input_embeddings().num_embeddings == len(proc.tokenizer) + 256
    with pytest.raises(ValueError, match="hidden"):
        tiny_config(proc.tokenizer, hidden=40)


def test_processor_without_torchvision_expands_image_tokens():
    model, proc = tiny()
    text = proc.apply_chat_template(
        [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "x"}]}],
        add_generation_prompt=True, tokenize=False,
    )
    inputs = proc(text=[text], images=[image(0, 112)], return_tensors="pt")
    n_img = int((inputs["input_ids"] == model.config.image_token_id).sum())
    assert n_img == int(inputs["image_grid_thw"].prod()) // 4 == 16
    with torch.no_grad():
        out = model(**inputs)
    assert torch.isfinite(out.logits).all()


def test_save_load_round_trip(tmp_path):
    model, proc = build_tiny_vlm(hidden=32, seed=3)
    folder = save_tiny(model, proc, tmp_path / "tiny")
    assert (folder / "config.json").is_file() and (folder / "tokenizer.json").is_file()
    assert (folder / "model.safetensors").is_file() and is_tiny_folder(folder)
    model2, proc2 = load_tiny(folder)
    assert isinstance(proc2, TinyQwenVLProcessor)
    text = "<|im_start|>user\n<|vision_start|><|image_pad|><|vision_end|>hello<|im_end|>\n"
    a = proc(text=[text], images=[image(1)], return_tensors="pt")
    b = proc2(text=[text], images=[image(1)], return_tensors="pt")
    assert torch.equal(a["input_ids"], b["input_ids"])
    with torch.no_grad():
        np.testing.assert_allclose(model(**a).logits.numpy(), model2(**b).logits.numpy(), atol=1e-6)


def test_seed_controls_weights():
    a, _ = build_tiny_vlm(hidden=32, seed=1)
    b, _ = build_tiny_vlm(hidden=32, seed=1)
    c, _ = build_tiny_vlm(hidden=32, seed=2)
    wa, wb, wc = (m.get_input_embeddings().weight for m in (a, b, c))
    assert torch.equal(wa, wb) and not torch.equal(wa, wc)


def test_a_domain_corpus_makes_domain_text_shorter_and_keeps_answers_single_tokens():
    text = "VISIBLE OBJECTS: alphabet soup [54, 109, 77, 138], basket [171, 102, 238, 167] MOVE: move right"
    corpus = [text.replace("54", str(n)).replace("109", str(n + 7)) for n in range(40, 200)]
    plain, domain = build_tiny_tokenizer(), build_tiny_tokenizer(2048, corpus)
    assert len(domain.encode(text, add_special_tokens=False)) < 0.7 * len(plain.encode(text, add_special_tokens=False))
    assert domain.decode(domain.encode(text, add_special_tokens=False)) == text
    assert build_tiny_tokenizer(2048, corpus).get_vocab() == domain.get_vocab()  # deterministic
    for w in ("yes", "no"):
        assert len(domain.encode(w, add_special_tokens=False)) == 1
