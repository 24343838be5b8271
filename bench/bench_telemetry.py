"""Telemetry loading speed on a one-hour .tlog written by the simulator's writer, against plain
pymavlink ``recv_match`` iteration over the same file in the same run.

    python bench/bench_telemetry.py [--keep PATH]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from fieldcount.sim import load_scenario, prepare
from fieldcount.sim.tlog import write_tlog


def make_hour_log(path: Path) -> dict:
    sc = load_scenario("calm").replace(
        orchard={"rows": 60, "trees_per_row": 250, "row_spacing_m": 6.0, "tree_spacing_m": 4.0},
        flight={"speed_mps": 6.0},
        telemetry={"position_hz": 50.0, "attitude_hz": 200.0, "gps_hz": 10.0},
    )
    fl = prepare(sc)
    rng = np.random.default_rng(1)
    st = write_tlog(
        path,
        fl.reported,
        fl.truth,
        fl.frame,
        sc.home_alt_amsl_m,
        sc.telemetry,
        sc.gnss,
        sc.flight,
        fl.boot_utc,
        rng,
    )
    return {
        "duration_s": float(fl.truth.t_boot_s[-1] - fl.truth.t_boot_s[0]),
        "messages": sum(st.messages.values()),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keep", type=Path, default=None)
    args = ap.parse_args()
    from pymavlink import mavutil

    from fieldcount.telemetry import read_log

    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or Path(tmp) / "hour.tlog"
        t = time.perf_counter()
        made = make_hour_log(path)
        t_make = time.perf_counter() - t
        size_mb = path.stat().st_size / 1e6
        print(
            f"log: {made['duration_s'] / 3600:.2f} h, {made['messages']} messages, "
            f"{size_mb:.1f} MB (written in {t_make:.1f} s)"
        )

        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = read_log(path)
        t_ours = time.perf_counter() - t
        print(
            f"fieldcount read_log (trajectory built):      {t_ours:7.2f} s "
            f"({len(tr.t_pos)} positions, {len(tr.t_att)} attitudes)"
        )

        t = time.perf_counter()
        conn = mavutil.mavlink_connection(str(path))
        n = 0
        while conn.recv_match() is not None:
            n += 1
        t_plain = time.perf_counter() - t
        print(f"pymavlink recv_match(), every message:       {t_plain:7.2f} s ({n} messages)")

        t = time.perf_counter()
        conn = mavutil.mavlink_connection(str(path))
        types = ["SYSTEM_TIME", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE", "HOME_POSITION"]
        m = 0
        while conn.recv_match(type=types) is not None:
            m += 1
        t_typed = time.perf_counter() - t
        print(f"pymavlink recv_match(type=[5 types]):        {t_typed:7.2f} s ({m} messages)")
        print(
            f"speed-up: {t_plain / t_ours:.1f}x against plain recv_match, "
            f"{t_typed / t_ours:.1f}x against type-filtered recv_match"
        )


if __name__ == "__main__":
    main()
