"""The controller benchmark's targets (issue 4's), where a failed controller never meets one.

``python -m tools.bench_controllers`` reports them; a failed episode (the range of motion left)
makes its controller ``status: "failed"`` and every comparison involving it unmet.
"""

from __future__ import annotations

from typing import Any

from exo_pin.conventions import JOINTS


def targets(results: dict[str, Any]) -> dict[str, Any]:
    """Issue 4's targets. A failed TD3 meets none of them; against a failed PD or constant scale
    the comparison is not met either (``ratio: null``): a failure never ranks as good."""
    pd, td3, const = results["pd"], results["td3"], results["best_constant"]
    ok = {name: row["status"] == "ok" for name, row in results.items()}
    ratio = td3["rmse_sum_deg"] / pd["rmse_sum_deg"] if ok["td3"] and ok["pd"] else None
    return {
        "td3_rmse_sum_at_most_0.7x_pd": {
            "ratio": None if ratio is None else round(ratio, 4),
            "met": ratio is not None and ratio <= 0.7,
        },
        "td3_not_worse_than_pd_per_joint": {
            "met": ok["td3"]
            and ok["pd"]
            and all(td3["rmse_deg"][j] <= pd["rmse_deg"][j] for j in JOINTS)
        },
        "td3_no_rom_violations": {"met": ok["td3"] and td3["rom_violations"] == 0},
        "td3_at_least_as_good_as_best_constant": {
            "td3_rmse_sum_deg": td3["rmse_sum_deg"],
            "best_constant_rmse_sum_deg": const["rmse_sum_deg"],
            "met": ok["td3"]
            and ok["best_constant"]
            and td3["rmse_sum_deg"] <= const["rmse_sum_deg"],
        },
    }
