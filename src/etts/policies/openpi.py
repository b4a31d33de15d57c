"""`openpi`: any policy served with openpi's websocket protocol (π0, π0-FAST, π0.5 ...).

The client is `openpi_client.WebsocketClientPolicy`: on connect the server sends its metadata
(msgpack-numpy), then each request is an observation dict and each reply a dict with `actions`
(an (H, D) chunk). Requests follow openpi's LIBERO example by default — images under
`observation/image` and `observation/wrist_image` (uint8, resized with padding to 224), the state
under `observation/state`, the text under `prompt` — and every key is configurable. Images are
sent as openpi's LIBERO checkpoints were trained: LIBERO's bottom-up renders rotated by 180
degrees, which is our upright images mirrored left-right (`image_transform: hflip`; `none` for
models trained on upright images, e.g. openpi's DROID checkpoints).

openpi policies sample (flow-matching noise / FAST tokens) on the server with its own generator,
so N action samples per reasoning are N repeated calls; the client cannot seed them. The
reasoning (a subtask text) comes from a planner, as in `composed`; with the default `fixed`
planner it is the instruction itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etts.config import knob
from etts.policies.base import PolicyConfig
from etts.policies.composed import ComposedPolicy, FixedPlannerConfig, PlannerConfig
from etts.policies.conventions import ImageTransform, transform_image
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning

SERVE_EXTRA = "pip install 'etts[serve]'"


@POLICIES.register("openpi")
@dataclass
class OpenPIConfig(PolicyConfig):
    """A remote openpi policy server.

    Attributes:
        host: server host, or a full `ws://` / `wss://` URI.
        port: server port (null when `host` is a URI that includes it).
        api_key: sent as `Authorization: Api-Key ...` when set.
        images: request key -> observation camera name (an integer string picks by position).
        state_key: request key of `Observation.state` (null: not sent).
        prompt_key: request key of the text prompt.
        image_size: images are resized with padding to this square size (0: sent unchanged).
        image_transform: applied to our upright images before sending (`hflip`: openpi's LIBERO
            training images; `none`, `vflip`, `rot180`).
        action_horizon: keep the first H actions of each chunk (null: all).
        extra: constant entries added to every request.
        planner: writes the subtask reasoning (`fixed`: the instruction).
    """

    host: str = "localhost"
    port: int | None = 8000
    api_key: str | None = None
    images: dict[str, str] = field(
        default_factory=lambda: {"observation/image": "0", "observation/wrist_image": "1"}
    )
    state_key: str | None = "observation/state"
    prompt_key: str = "prompt"
    image_size: int = knob(224, ge=0)
    image_transform: ImageTransform = "hflip"
    action_horizon: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    planner: PlannerConfig = field(default_factory=FixedPlannerConfig)

    def build(self, **context: Any) -> ComposedPolicy | OpenPIActor:
        """The actor behind its planner; the bare actor when built as a `composed` policy's actor."""
        if context.get("role") == "actor":
            return OpenPIActor(self)
        return ComposedPolicy(self.planner.build(**context), OpenPIActor(self), actor_prompt="subtask")


class OpenPIActor:
    """Implements `etts.protocols.ReasoningPolicy` over an openpi websocket connection.

    `sample_reasoning` returns the instruction as a one-line `text` trace; wrap it in
    `ComposedPolicy` (as `OpenPIConfig.build` does) for planner reasoning.
    """

    reasoning_format = "text"

    def __init__(self, config: OpenPIConfig) -> None:
        try:
            from openpi_client import websocket_client_policy
        except ImportError as e:  # pragma: no cover - CI installs the extra
            raise ImportError(f"the openpi policy needs openpi-client: {SERVE_EXTRA}") from e
        self.config = config
        try:
            self.client = websocket_client_policy.WebsocketClientPolicy(config.host, config.port, config.api_key)
        except OSError as e:
            where = config.host if config.port is None else f"{config.host}:{config.port}"
            raise ConnectionError(f"openpi: no policy server at {where}: {e}") from e
        self.metadata: dict[str, Any] = dict(self.client.get_server_metadata() or {})
        self.action_dim = int(self.metadata.get("action_dim", 0)) or -1  # learnt from the first reply

    def reset(self) -> None:
        self.client.reset()

    def request(self, obs: Observation, text: str) -> dict[str, Any]:
        """The observation dict sent to the server."""
        from openpi_client import image_tools

        names = list(obs.images)
        req: dict[str, Any] = dict(self.config.extra)
        for key, cam in self.config.images.items():
            if cam.isdigit() and cam not in obs.images:
                cam = names[int(cam)] if int(cam) < len(names) else ""
            if cam not in obs.images:
                continue  # e.g. no wrist camera in this env
            img = transform_image(np.asarray(obs.images[cam]), self.config.image_transform)
            if self.config.image_size:
                img = image_tools.resize_with_pad(img, self.config.image_size, self.config.image_size)
            req[key] = image_tools.convert_to_uint8(img)
        if self.config.state_key:
            req[self.config.state_key] = np.asarray(obs.state, dtype=np.float32)
        req[self.config.prompt_key] = text
        return req

    def infer(self, obs: Observation, text: str) -> np.ndarray:
        """One call: the (H, D) action chunk for `text`."""
        reply = self.client.infer(self.request(obs, text))
        chunk = np.asarray(reply["actions"], dtype=np.float64)
        chunk = chunk.reshape(1, -1) if chunk.ndim == 1 else chunk
        if self.config.action_horizon:
            chunk = chunk[: self.config.action_horizon]
        self.action_dim = int(chunk.shape[-1])
        return chunk

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        text = " ".join(prompt.instruction.split())
        return [Reasoning(text=text, format="text", fields={"subtask": text}) for _ in range(n)]

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """(n, H, D) chunks from n calls ((n, D) when the server returns single actions)."""
        chunks = np.stack([self.infer(obs, prompt.instruction) for _ in range(n)])
        return chunks[:, 0] if chunks.shape[1] == 1 else chunks
