"""The study's summary over seeds and its check of the paper's claims (controllers.study)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from controllers.study import Run, claims, summarize


def _metrics(hip: float, knee: float) -> dict[str, Any]:
    return {"rmse_deg": {"hip": hip, "knee": knee}, "rom_violations": 0, "velocity_clips": 0}


def test_study_summary_spread_and_claims() -> None:
    controllers = {"pd": _metrics(2.0, 1.0), "const:2/2": _metrics(1.0, 0.5)}
    values = {
        "ppo": [(2.1, 1.0), (1.9, 1.0), (2.0, 1.1)],
        "td3_dense": [(1.2, 0.8), (1.4, 0.8), (1.3, 0.8)],
        "td3_sparse": [(1.1, 0.5), (1.0, 0.6), (1.2, 0.4)],
    }
    runs = []
    for algorithm, per_seed in values.items():
        for seed, (hip, knee) in enumerate(per_seed):
            controllers[f"{algorithm}/s{seed}"] = _metrics(hip, knee)
            runs.append(
                Run(algorithm, seed, Path("x.pt"), {"wall_time_s": 10.0 + seed, "frames": 5})
            )
    rows = summarize(controllers, runs, ["const:2/2"])
    hip = rows["td3_sparse"]["rmse_deg"]["hip"]
    assert hip["mean"] == pytest.approx(1.1) and hip["std"] == pytest.approx(0.1)
    assert (hip["min"], hip["max"]) == (1.0, 1.2)
    assert rows["ppo"]["ratio_to_pd"]["mean"] == pytest.approx(3.0333333 / 3.0)
    assert rows["pd"]["rmse_sum_deg"]["std"] == 0.0
    assert rows["td3_dense"]["train_wall_time_s"]["mean"] == pytest.approx(11.0)
    text = claims(rows)
    assert "is TD3 sparse (1.60 deg" in text[0] and text[0].endswith("our result agrees.")
    assert "difference 0.50 deg, larger than the seed spread of 0.10 deg" in text[0]
    assert "no reduction on average: our result agrees" in text[1]
    assert "better than PD on every seed" in text[2] and "better than PD on every seed" in text[3]
    assert "gives 1.50 deg" in text[4] and "better than it on the mean: none" in text[4]
    assert text[5].endswith("our result agrees.")  # knee: sparse 0.50 < dense 0.80
    rows["td3_dense"]["rmse_deg"]["knee"] = {"mean": 0.52, "std": 0.05, "min": 0.5, "max": 0.6}
    assert claims(rows)[5].endswith(
        "cannot tell the two apart at this budget (within the seed spread)."
    )
    rows["ppo"]["ratio_to_pd"] = {"mean": 0.8, "min": 0.7, "max": 0.95}
    assert (
        "20% on average, over 10% on some seeds only: our result partly agrees" in claims(rows)[1]
    )
