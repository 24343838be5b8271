"""fieldcount batch on Dask: a LocalCluster of 2 workers, a retried segment, and a separately
started `dask scheduler` / `dask worker` pair on loopback."""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from builders import read_csv
from click.testing import CliRunner
from ports import free_port

from fieldcount.cli import cli
from fieldcount.scale.batch import run_batch
from fieldcount.scale.manifest import FlightSpec

pytest.importorskip("dask.distributed")


def spec(out, meta, name, **kw):
    return FlightSpec(
        name=name,
        video=str(out / "flight.mp4"),
        telemetry=str(out / "flight.tlog"),
        camera=str(out / "camera.toml"),
        video_start=meta["video"]["start_utc"],
        **kw,
    )


def trees(folder: Path) -> list[tuple[float, float]]:
    return sorted((float(r["lat"]), float(r["lon"])) for r in read_csv(folder / "trees.csv"))


def same_trees(a: Path, b: Path, tol_m: float = 0.15) -> None:
    # (a crown is placed on its own plane from the parallax of its frames: a segment seam that
    # restarts the image motion changes a few of them, which moves a weakly seen crown by cm)
    ta, tb = trees(a), trees(b)
    assert len(ta) == len(tb)
    import numpy as np
    from scipy.spatial import cKDTree

    from fieldcount.geo.frames import LocalFrame

    fr = LocalFrame(ta[0][0], ta[0][1], 0.0)
    pa = fr.to_enu(*np.array(ta).T)[:, :2]
    pb = fr.to_enu(*np.array(tb).T)[:, :2]
    assert cKDTree(pb).query(pa)[0].max() < tol_m


def test_local_cluster_of_two_equals_serial_and_merges_fields(tiny_flight, tiny_results, tmp_path):
    out, meta = tiny_flight
    n = meta["video"]["frames"]
    flights = [
        spec(out, meta, "full", field="orchard", survey="2026-05"),
        spec(out, meta, "west", field="orchard", survey="2026-06", stop=n // 2 + 20),
        spec(out, meta, "east", field="orchard", survey="2026-06", start=n // 2 - 20),
        FlightSpec(
            name="broken",
            video=str(tmp_path / "missing.mp4"),
            telemetry="x.tlog",
            camera="sony_dsc_h90",
            field="orchard",
            survey="2026-06",
        ),
    ]
    messages: list[str] = []
    res = run_batch(
        flights, tmp_path / "b", workers=2, segment_s=1.5, overlap_s=1.0, progress=messages.append
    )
    s = res.summary
    assert s["workers"] == 2
    assert s["failed"] == ["broken"] and "missing.mp4" in s["flights"]["broken"]["error"]
    assert s["flights"]["full"]["status"] == "done" and s["flights"]["full"]["segments"] >= 3
    same_trees(tiny_results, tmp_path / "b" / "flights" / "full")
    assert any("segment" in m for m in messages) and any("FAILED" in m for m in messages)
    # the two halves of one survey: one inventory, the trees of the overlap counted once
    full_n = len(trees(tiny_results))
    merged = s["fields"]["orchard"]["surveys"]["2026-06"]
    assert merged["trees_before_merge"] > full_n
    # (each half is under 4 s of video: a crown seen in a second of it has a weak parallax,
    # and two of the halves' copies may land beyond the merge radius: 2 at most)
    assert abs(merged["trees"] - full_n) <= 2
    field_dir = tmp_path / "b" / "fields" / "orchard"
    for name in ("trees.csv", "density.tif", "missing.geojson", "report.html"):
        assert (field_dir / "2026-06" / name).exists()
    change = s["fields"]["orchard"]["changes"][0]
    assert (change["from"], change["to"]) == ("2026-05", "2026-06")
    assert change["new"] + change["gone"] <= 2 and change["same"] + change["grown"] >= full_n - 2
    feats = json.loads(Path(change["file"]).read_text())["features"]
    assert {f["properties"]["status"] for f in feats} <= {"new", "gone", "grown", "shrunk", "same"}
    on_disk = json.loads((tmp_path / "b" / "batch_summary.json").read_text())
    assert on_disk["failed"] == ["broken"]


def test_a_failed_segment_is_retried(tiny_flight, tiny_results, tmp_path, monkeypatch):
    from dask.distributed import LocalCluster

    import fieldcount.scale.batch as batch

    out, meta = tiny_flight
    real = batch._track_segment
    calls = {"n": 0}

    def flaky(prep, seg, st, stride):
        calls["n"] += 1
        if seg.index == 1 and calls.setdefault("failed", 0) == 0:
            calls["failed"] = 1
            raise OSError("worker lost its mount")
        return real(prep, seg, st, stride)

    monkeypatch.setattr(batch, "_track_segment", flaky)
    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        res = run_batch(
            [spec(out, meta, "f")],
            tmp_path / "b",
            cluster=cluster,
            segment_s=2.0,
            overlap_s=1.0,
            retries=1,
        )
    assert calls["failed"] == 1 and res.summary["failed"] == []
    same_trees(tiny_results, tmp_path / "b" / "flights" / "f")
    # without retries the flight fails, and says why
    calls.pop("failed")
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        res = run_batch(
            [spec(out, meta, "f")],
            tmp_path / "c",
            cluster=cluster,
            segment_s=2.0,
            overlap_s=1.0,
            retries=0,
        )
    assert res.summary["failed"] == ["f"] and "mount" in res.flights["f"]["error"]


def test_separate_scheduler_and_worker_on_loopback(tiny_flight, tiny_results, tmp_path):
    out, meta = tiny_flight
    port = free_port(socket.SOCK_STREAM)
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    sched = subprocess.Popen(
        [*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_worker",
            f"tcp://127.0.0.1:{port}",
            "--nthreads",
            "1",
            "--nworkers",
            "2",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        from dask.distributed import Client

        deadline = time.time() + 60
        with Client(f"tcp://127.0.0.1:{port}", timeout=60) as c:
            while len(c.scheduler_info()["workers"]) < 2 and time.time() < deadline:
                time.sleep(0.2)
        manifest = tmp_path / "m.toml"
        manifest.write_text(
            f'[[flight]]\nname = "f"\nvideo = "{out / "flight.mp4"}"\n'
            f'telemetry = "{out / "flight.tlog"}"\ncamera = "{out / "camera.toml"}"\n'
            f'video_start = "{meta["video"]["start_utc"]}"\n'
        )
        r = CliRunner().invoke(
            cli,
            [
                "batch",
                str(manifest),
                "--out",
                str(tmp_path / "b"),
                "--scheduler",
                f"tcp://127.0.0.1:{port}",
                "--segment-s",
                "2",
                "--overlap-s",
                "1",
            ],
        )
        assert r.exit_code == 0, r.output
        assert "1 of 1 flights done" in r.output and "on 2 workers" in r.output
        same_trees(tiny_results, tmp_path / "b" / "flights" / "f")
    finally:
        worker.terminate()
        sched.terminate()
        worker.wait(30)
        sched.wait(30)


def test_unreachable_scheduler_is_one_line(tmp_path, tiny_flight):
    out, meta = tiny_flight
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        f"name,video,telemetry,camera\nf,{out / 'flight.mp4'},"
        f"{out / 'flight.tlog'},{out / 'camera.toml'}\n"
    )
    r = CliRunner().invoke(
        cli,
        [
            "batch",
            str(manifest),
            "--out",
            str(tmp_path / "b"),
            "--scheduler",
            f"tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}",
            "--connect-timeout",
            "1",
        ],
    )
    assert r.exit_code == 1 and "cannot reach the Dask scheduler" in r.output
