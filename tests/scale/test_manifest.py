"""Batch manifests in TOML and CSV, and their errors."""

import pytest

from fieldcount.errors import ConfigError
from fieldcount.scale.manifest import read_manifest


def test_toml_manifest_with_defaults(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(
        '[defaults]\ncamera = "sony_dsc_h90"\nsync = "auto"\n\n'
        '[[flight]]\nname = "a"\nfield = "f1"\nsurvey = "2026-05"\nvideo = "a.mp4"\n'
        'telemetry = "a.tlog"\nframes = "10:200"\nstride = 2\n\n'
        '[[flight]]\nname = "b"\nvideo = "/abs/b.mp4"\ntelemetry = "b.tlog"\n'
        'camera = "cams/x.toml"\ntime_offset_s = 1.5\n'
    )
    a, b = read_manifest(p)
    assert a.camera == "sony_dsc_h90" and a.sync == "auto" and a.video == str(tmp_path / "a.mp4")
    assert (a.start, a.stop, a.stride, a.field, a.survey) == (10, 200, 2, "f1", "2026-05")
    assert b.video == "/abs/b.mp4" and b.camera == str(tmp_path / "cams/x.toml")
    assert b.time_offset_s == 1.5 and b.field == "field"


def test_csv_manifest(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text(
        "name,field,video,telemetry,camera,video_start,stride\n"
        "a,f,a.mp4,a.tlog,sony_dsc_h90,2026-05-01T10:00:00Z,\n"
        "b,f,b.mp4,b.tlog,sony_dsc_h90,,3\n"
    )
    a, b = read_manifest(p)
    assert a.video_start == "2026-05-01T10:00:00Z" and a.stride == 1 and b.stride == 3


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            '[[flight]]\nname = "a"\nvideo = "a"\ntelemetry = "t"\n',
            r"flight\[0\]: missing key 'camera'",
        ),
        (
            '[[flight]]\nname = "a"\nvideo = "a"\ntelemetry = "t"\ncamera = "c"\ncolour = 1\n',
            r"flight\[0\]: unknown key 'colour'",
        ),
        ('[[flight]]\nname = "a/b"\nvideo = "a"\ntelemetry = "t"\ncamera = "c"\n', "a plain name"),
        (
            '[[flight]]\nname = "a"\nvideo = "a"\ntelemetry = "t"\ncamera = "c"\nframes = "x:y"\n',
            "A:B frame numbers",
        ),
        (
            '[[flight]]\nname = "a"\nvideo = "a"\ntelemetry = "t"\ncamera = "c"\n'
            '[[flight]]\nname = "a"\nvideo = "a"\ntelemetry = "t"\ncamera = "c"\n',
            "used twice",
        ),
        ("[other]\n", "unknown table 'other'"),
        ("", "no flights"),
        ("[[flight]\n", "not valid TOML"),
    ],
)
def test_manifest_errors_name_the_file_and_place(tmp_path, text, match):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        read_manifest(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_csv_without_header(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("")
    with pytest.raises(ConfigError, match="line 1"):
        read_manifest(p)
