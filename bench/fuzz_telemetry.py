"""Fuzz the log readers for a while: random byte mutations, insertions, deletions and
truncations of real and simulated logs. Anything but a FieldcountError escaping is a bug.

    python bench/fuzz_telemetry.py [--seconds 180] LOG [LOG ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

from fieldcount.errors import FieldcountError
from fieldcount.telemetry import read_log


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 40))):
        op = rng.integers(0, 4)
        i = int(rng.integers(0, max(len(b), 1)))
        if op == 0 and b:
            b[i % len(b)] = int(rng.integers(0, 256))
        elif op == 1:
            b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8))
        elif op == 2 and b:
            del b[i : i + int(rng.integers(1, 30))]
        else:
            b = b[: int(rng.integers(len(b) // 4, len(b) + 1))] if b else b
    return bytes(b)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--keep-last", default=None, help="copy each input here before reading it")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    seeds = [(p.suffix, p.read_bytes()[:200_000]) for p in a.logs]
    n = ok = handled = escaped = 0
    t_end = time.time() + a.seconds
    with tempfile.TemporaryDirectory() as tmp:
        while time.time() < t_end:
            suffix, data = seeds[n % len(seeds)]
            p = Path(tmp) / f"fuzz{suffix}"
            p.write_bytes(mutate(data, rng))
            n += 1
            if a.keep_last:  # the input being read, kept for a post-mortem if a reader hangs
                (Path(a.keep_last)).write_bytes(p.read_bytes())
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    read_log(p)
                ok += 1
            except FieldcountError:
                handled += 1
            except Exception:
                escaped += 1
                if escaped <= 5:
                    traceback.print_exc()
    print(
        f"{n} mutated logs in {a.seconds:.0f} s: {ok} loaded, {handled} refused with a "
        f"FieldcountError, {escaped} escaped"
    )


if __name__ == "__main__":
    main()
