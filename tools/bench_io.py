"""Benchmark of reading inputs: leader recordings and device logs, time and memory vs length.

Prints JSON. Issue 11: reading a leader recording of 1, 3 and 10 minutes and a device log of 0.2,
0.6 and 2 million rows must take time and memory growing linearly with the size.

* Leader recordings: CSV ``time_s,hip_rad,knee_rad``, the bundled gait cycle (247 samples per
  1.1 s stride) repeated for 55, 164 and 545 strides (60.5 s, 180.4 s, 599.5 s), read through the
  public pipeline ``build_reference(ReferenceConfig(source=csv), EPISODE_DURATION, 0.0, None)``
  (CSV reader, periodic spline, low-pass, IMU sampling, reconstruction of a 4.4 s episode).
* Device logs: ``DeviceLog.from_csv`` of logs of 0.2, 0.6 and 2 million rows at 500 Hz.

Each size runs in its own child process (``python -m tools.bench_io --child KIND PATH``) under an
address-space limit (``--memory-limit-gb``, default 3), so a run that would need gigabytes fails
alone with a MemoryError instead of swapping the machine. The child measures the wall time of the
read and its peak resident memory above the resident memory before it (Linux: the peak is reset
through ``/proc/self/clear_refs`` and read from ``VmHWM``; elsewhere ``ru_maxrss``).

For each pair of successive sizes the JSON gives the size ratio and the time and memory ratios,
and the growth exponents ``log(ratio) / log(size ratio)`` from the smallest to the largest size (1:
linear, 2: quadratic). The verdict is ``linear`` when both exponents are at most 1.25 and every
size ran, ``superlinear`` when one is larger, ``failed`` when a size did not run.

    python -m tools.bench_io [--quick] [--only leader|log] [--memory-limit-gb 3] [--timeout 60]

``--quick`` uses sizes ten times smaller (6, 18, 60 s recordings; 20k, 60k, 200k rows).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION

#: Strides of the leader recordings (55 x 1.1 s = 1 minute, 3 and 10 minutes).
LEADER_STRIDES = (55, 164, 545)
#: Rows of the device logs.
LOG_ROWS = (200_000, 600_000, 2_000_000)
#: Growth exponent up to which a cost counts as linear.
LINEAR_EXPONENT = 1.25
#: Device log rate [Hz].
LOG_RATE = 500.0


# --- the inputs ----------------------------------------------------------------------------------
def write_leader_csv(path: Path, strides: int) -> int:
    """The bundled gait cycle repeated ``strides`` times at 1.1 s, plus the closing row."""
    from exo_pin.gait.leader import load_gait_cycle

    cycle = load_gait_cycle()
    angles = np.vstack([np.tile(cycle, (strides, 1)), cycle[:1]])
    time_s = np.arange(len(angles)) * (CYCLE_DURATION / len(cycle))
    rows = [f"{t:.9f},{h:.9f},{k:.9f}" for t, (h, k) in zip(time_s, angles, strict=True)]
    path.write_text("time_s,hip_rad,knee_rad\n" + "\n".join(rows) + "\n")
    return len(rows)


def write_device_log(path: Path, rows: int) -> int:
    """A device log of ``rows`` samples at 500 Hz: smooth joint motion, torques (periodic, 2 s)."""
    from exo_pin.sysid.device_log import CSV_COLUMNS

    period = int(2 * LOG_RATE)
    t = np.arange(period) / LOG_RATE
    w = 2 * math.pi / 2.0
    body = [
        f"{0.4 * math.sin(w * s):.9g},{0.8 + 0.5 * math.cos(w * s):.9g},"
        f"{12 * math.sin(2 * w * s):.9g},{4 * math.cos(3 * w * s):.9g}"
        for s in t
    ]
    with path.open("w") as handle:
        handle.write(",".join(CSV_COLUMNS) + "\n")
        step = 100_000
        for start in range(0, rows, step):
            stop = min(rows, start + step)
            handle.write(
                "\n".join(f"{k / LOG_RATE:.3f},{body[k % period]}" for k in range(start, stop))
                + "\n"
            )
    return rows


# --- the child: one read, measured ---------------------------------------------------------------
def _status_kb(key: str) -> int | None:
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


def child(kind: str, path: Path) -> dict[str, Any]:
    """Read ``path`` once as ``kind`` (``leader`` or ``log``); time and peak RSS growth."""
    import gc

    from exo_pin.gait.reference import ReferenceConfig, build_reference
    from exo_pin.sysid.device_log import DeviceLog

    gc.collect()
    before_kb = _status_kb("VmRSS")
    exact = before_kb is not None and _reset_peak()
    if not exact:
        before_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    if kind == "leader":
        ref = build_reference(ReferenceConfig(source=str(path)), EPISODE_DURATION, 0.0, None)
        what = {"episode_steps": ref.n_steps}
    else:
        log = DeviceLog.from_csv(path)
        what = {"samples": len(log)}
    elapsed = time.perf_counter() - t0
    peak_kb = _status_kb("VmHWM") if exact else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "time_s": elapsed,
        "peak_rss_growth_mb": max(0, (peak_kb or 0) - (before_kb or 0)) / 1024,
        "memory_method": "VmHWM after clear_refs" if exact else "ru_maxrss",
        **what,
    }


def _run_child(kind: str, path: Path, limit_gb: float, timeout: float) -> dict[str, Any]:
    limit = int(limit_gb * 2**30)

    def cap() -> None:  # runs in the child before exec
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    cmd = [sys.executable, "-m", "tools.bench_io", "--child", kind, str(path)]
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=cap, check=False
        )
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"did not finish within {timeout:g} s"}
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        return {"ok": False, "error": f"exit {proc.returncode}: {tail[-300:]}"}
    return {"ok": True, **json.loads(proc.stdout.strip().splitlines()[-1])}


# --- the verdict -------------------------------------------------------------------------------
def growth(sizes: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Ratios between successive sizes and the growth exponents of time and memory."""
    pairs = []
    for a, b in zip(sizes, sizes[1:], strict=False):
        pair: dict[str, Any] = {"from": a[key], "to": b[key], "size_ratio": b[key] / a[key]}
        if a["ok"] and b["ok"]:
            pair["time_ratio"] = b["time_s"] / a["time_s"]
            mem_a, mem_b = a["peak_rss_growth_mb"], b["peak_rss_growth_mb"]
            pair["memory_ratio"] = mem_b / mem_a if mem_a > 0 else None
        pairs.append(pair)
    out: dict[str, Any] = {"pairs": pairs}
    first, last = sizes[0], sizes[-1]
    if not all(s["ok"] for s in sizes):
        failed = [s[key] for s in sizes if not s["ok"]]
        out["verdict"] = f"failed: {key} {failed} did not run (see their errors)"
        return out
    span = math.log(last[key] / first[key])
    out["time_exponent"] = math.log(last["time_s"] / first["time_s"]) / span
    mem_first = max(first["peak_rss_growth_mb"], 1.0)  # below 1 MB the peak is noise
    out["memory_exponent"] = math.log(max(last["peak_rss_growth_mb"], 1.0) / mem_first) / span
    worst = max(out["time_exponent"], out["memory_exponent"])
    out["verdict"] = (
        f"linear (exponents <= {LINEAR_EXPONENT})"
        if worst <= LINEAR_EXPONENT
        else f"superlinear (exponent {worst:.2f} > {LINEAR_EXPONENT})"
    )
    return out


def bench(quick: bool, limit_gb: float, timeout: float, only: str | None = None) -> dict[str, Any]:
    scale = 10 if quick else 1
    result: dict[str, Any] = {
        "benchmark": "bench_io",
        "quick": quick,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "memory_limit_gb_per_size": limit_gb,
    }
    with tempfile.TemporaryDirectory(prefix="bench_io_") as tmp:
        folder = Path(tmp)
        leader = []
        for strides in LEADER_STRIDES if only in (None, "leader") else ():
            n = max(2, strides // scale)
            path = folder / f"leader_{n}.csv"
            rows = write_leader_csv(path, n)
            entry = {"strides": n, "minutes": round(n * CYCLE_DURATION / 60, 2), "rows": rows}
            entry["file_mb"] = path.stat().st_size / 1e6
            entry.update(_run_child("leader", path, limit_gb, timeout))
            leader.append(entry)
            path.unlink()
        if leader:
            result["leader_csv"] = {
                "pipeline": "build_reference(ReferenceConfig(source=csv), 4.4 s episode)",
                "sizes": leader,
                **growth(leader, "rows"),
            }
        logs = []
        for rows in LOG_ROWS if only in (None, "log") else ():
            n = rows // scale
            path = folder / f"log_{n}.csv"
            write_device_log(path, n)
            entry = {"rows": n, "file_mb": path.stat().st_size / 1e6}
            entry.update(_run_child("log", path, limit_gb, timeout))
            logs.append(entry)
            path.unlink()
        if logs:
            reader = "DeviceLog.from_csv"
            result["device_log"] = {"reader": reader, "sizes": logs, **growth(logs, "rows")}
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes ten times smaller")
    parser.add_argument(
        "--memory-limit-gb", type=float, default=3.0, help="address-space limit per size [GiB]"
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="time limit per size [s]")
    parser.add_argument("--only", choices=("leader", "log"), help="run one of the two benchmarks")
    parser.add_argument("--child", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], Path(args.child[1]))))
        return 0
    t0 = time.perf_counter()
    result = bench(args.quick, args.memory_limit_gb, args.timeout, args.only)
    result["total_wall_s"] = time.perf_counter() - t0
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
