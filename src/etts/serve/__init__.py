"""E-TTS behind openpi's websocket policy protocol, for robot clients (`etts serve`).

- `codec`: msgpack frames with numpy arrays, wire-compatible with `openpi_client.msgpack_numpy`
  but safe against untrusted input (no object arrays, sizes checked).
- `mapping`: robot observation dicts (LIBERO, DROID, tabletop key presets) -> `Observation`.
- `access`: loopback or an API key (both servers).
- `server`: the websocket server: metadata on connect, `infer`, `reset` control frames, `/healthz`.
- `build`: the server for a config's arm (`etts serve` is `etts.cli.serve`; `etts bench serve` is
  `etts.bench.serve`).

See `docs/serving.md`.
"""
