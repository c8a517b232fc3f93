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


def _smooth(hip: float, knee: float, hf: tuple[float, float], flips: tuple[float, float],
            chatter: int) -> dict[str, Any]:  # fmt: skip
    return {
        **_metrics(hip, knee),
        "torque_hf_fraction": {"hip": hf[0], "knee": hf[1]},
        "torque_sign_flip_rate": {"hip": flips[0], "knee": flips[1]},
        "saturation_fraction": {"hip": 0.1, "knee": 0.0},
        "chatter_events": {"hip": chatter, "knee": 0},
    }


def test_the_study_reports_the_torque_beside_the_rmse() -> None:
    controllers = {"pd": _smooth(2.0, 1.0, (1e-4, 4e-4), (0.01, 0.01), 0)}
    runs = []
    for seed, (hf_hip, chatter) in enumerate([(1.5e-4, 0), (2.5e-4, 0)]):
        controllers[f"td3_safe_sparse/s{seed}"] = _smooth(
            1.5, 0.8, (hf_hip, 4e-4), (0.012, 0.011), chatter
        )
        controllers[f"td3_sparse/s{seed}"] = _smooth(1.2, 0.6, (4e-3, 1e-2), (0.02, 0.03), 3)
        runs += [
            Run("td3_safe_sparse", seed, Path("a.pt"), {"wall_time_s": 1.0, "frames": 5}),
            Run("td3_sparse", seed, Path("b.pt"), {"wall_time_s": 1.0, "frames": 5}),
        ]
    rows = summarize(controllers, runs, [])
    assert set(rows) == {"pd", "td3_sparse", "td3_safe_sparse"}  # no empty groups
    safe = rows["td3_safe_sparse"]
    assert safe["torque_hf_fraction"]["hip"] == pytest.approx(2e-4)  # mean over the seeds
    assert safe["chatter_events"] == 0 and rows["td3_sparse"]["chatter_events"] == 6
    text = claims(rows)
    assert text[0].startswith("**The paper's claims are not checked**")
    (safe_line,) = [t for t in text if "TD3 safe sparse" in t]
    assert "HF fraction 2.0x / 1.0x PD's" in safe_line and safe_line.endswith(
        "PD-like by issue 16's rules."
    )
    (plain_line,) = [t for t in text if "**Torque of TD3 sparse:**" in t]
    assert "6 chatter events" in plain_line and plain_line.endswith("rules allow.")


def test_every_learned_algorithm_has_a_curve_colour() -> None:
    """The study's learning-curve figure failed at the end of a study (after every run) when
    ``LEARNED`` gained algorithms its palette did not cover."""
    from controllers.study import COLOURS, LEARNED

    assert list(COLOURS) == list(LEARNED)
    assert len(set(COLOURS.values())) == len(COLOURS)
