"""Markdown table of action-verifier calibrations (`calibration.json` files written by
`etts train calibrate-action-verifier`): the fit, its held-out metrics and the Ŝ_a it gives.

    python scripts/calibration_table.py src/etts/weights/action_verifier/calibration.json other.json
"""

from __future__ import annotations

import sys

import numpy as np

from etts.calibration import Calibration, sigmoid


def row(path: str) -> str:
    c = Calibration.load(path)
    i = c.info
    lab, sig = i["held_out_labels"], i["held_out_labels_sigmoid"]
    q = i["raw_score_quantiles"]
    s_hat = " / ".join(f"{float(c(np.array(q[k]))):.3f}" for k in ("0.05", "0.5", "0.95"))
    s_sig = " / ".join(f"{float(sigmoid(np.array(q[k]))):.3f}" for k in ("0.05", "0.5", "0.95"))
    return (f"| {c.method} | {c.scale:.3f} | {c.bias:.3f} | {i['fit_samples']} / {i['held_out_samples']} | "
            f"{i['held_out_pair_accuracy']:.3f} | {i['held_out_pair_nll']:.3f} | {lab['nll']:.3f} / {sig['nll']:.3f} | "
            f"{lab['ece']:.3f} / {sig['ece']:.3f} | {s_hat} | {s_sig} |")


def main(paths: list[str]) -> None:
    print("| method | a | b | states fit / held out | held-out pair acc. | held-out pair NLL | label NLL (fit / sigmoid) "
          "| label ECE (fit / sigmoid) | Ŝ_a at raw 5 / 50 / 95 % | sigmoid at raw 5 / 50 / 95 % |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        print(row(p))


if __name__ == "__main__":
    main(sys.argv[1:])
