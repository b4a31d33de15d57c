"""The embedded policy's action-chunk head: shapes, files next to the policy weights, and that the
policy's own action head is untouched by it."""

import pytest
import torch

from etts.models.checkpoint import load_model, random_model, save_model
from etts.models.chunk_head import (
    ChunkHead,
    ChunkHeadConfig,
    for_policy,
    has_chunk_head,
    load_chunk_head,
    sample_rows,
    save_chunk_head,
    weights_digest,
)
from etts.models.vocab import REASONING_FIELDS, Vocab, encode_labels
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _model_and_batch(n=6):
    s = synthetic.steps()
    m = random_model(Vocab.from_labels(s.labels), seed=0, **synthetic.SMALL)
    c = m.config
    lab = encode_labels(s.labels[:n], m.vocab, c.n_points, c.coord_size, c.coord_bins)
    r = {k: torch.from_numpy(lab[k]) for k in (*REASONING_FIELDS, "points")}
    h = m.encode(torch.from_numpy(s.agentview[:n]), torch.from_numpy(s.wrist[:n]), torch.from_numpy(s.state[:n]),
                 s.instructions[:n], [""] * n)
    return m, h, r


def test_head_shapes_and_samples_in_the_action_range():
    m, h, r = _model_and_batch()
    head = for_policy(m, horizon=5, hidden=16)
    assert head.config.input_dim == m.action_inputs(h, r).shape[1]
    logits = head(m.action_inputs(h, r))
    assert logits.shape == (6, 4, 7, 256)
    rows = sample_rows(m, head, h, r, 1.0, torch.Generator().manual_seed(0))
    assert rows.shape == (6, 4, 7) and rows.abs().max() <= 1.0
    again = sample_rows(m, head, h, r, 1.0, torch.Generator().manual_seed(0))
    assert torch.equal(rows, again)  # seeded
    greedy = sample_rows(m, head, h, r, 0.0, torch.Generator().manual_seed(1))
    assert torch.equal(greedy, m.bins_to_actions(logits.argmax(-1)))
    with pytest.raises(ValueError, match="horizon must be >= 2"):
        ChunkHead(ChunkHeadConfig(horizon=1))


def test_the_action_head_is_the_same_function_of_its_inputs():
    m, h, r = _model_and_batch()
    z = m.action_inputs(h, r)
    assert torch.equal(m.action_logits(h, r), m.action(z).view(len(h), 7, 256))


def test_files_sit_next_to_the_policy_and_are_refused_for_other_weights(tmp_path):
    m, h, r = _model_and_batch()
    folder = save_model(m, tmp_path / "policy")
    assert not has_chunk_head(folder)
    with pytest.raises(FileNotFoundError, match="etts train chunk-head"):
        load_chunk_head(folder)
    head = for_policy(m, 3, hidden=8, seed=2)
    head.config.policy_digest = weights_digest(folder)
    save_chunk_head(head, folder, half=True)
    assert has_chunk_head(folder)
    loaded = load_chunk_head(folder)
    assert loaded.config == head.config
    z = m.action_inputs(h, r)
    assert torch.allclose(loaded(z), head(z), atol=5e-2)  # float16 on disk
    # the policy folder still loads as before, the head files beside it
    assert all(torch.equal(a, b) for a, b in zip(load_model(folder).state_dict().values(), m.state_dict().values(), strict=True))
    save_model(random_model(m.vocab, seed=9, **synthetic.SMALL), folder)  # other policy weights
    with pytest.raises(ValueError, match="trained on policy weights"):
        load_chunk_head(folder)
