import dataclasses
import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldcount.config import (
    CameraConfig,
    DetectionConfig,
    Settings,
    SurveyConfig,
    TrackingConfig,
    from_mapping,
    load_camera,
    load_settings,
    resource_path,
    to_toml,
)
from fieldcount.errors import ConfigError, InputFileError


def test_default_preset_is_the_defaults():
    assert load_settings(resource_path("configs", "default.toml")) == Settings()
    assert load_settings(None) == Settings()


@pytest.mark.parametrize("name", ["sony_dsc_h90", "dji_phantom3"])
def test_shipped_camera_profiles_load_and_cite_a_source(name):
    cam = load_camera(name)
    assert cam.width > cam.height > 0
    assert cam.hfov_deg is not None and 40 < cam.hfov_deg < 100
    assert "specifications" in cam.source
    assert cam.mount.kind == "nadir"


def test_camera_profile_by_path_with_explicit_intrinsics(tmp_path):
    p = tmp_path / "cam.toml"
    p.write_text(
        "[camera]\nwidth = 640\nheight = 480\nfx = 500.0\ncy = 240.5\n"
        "distortion = [0.1, -0.02, 0.001, 0.0, 0.0]\n"
        "[camera.mount]\nroll_deg = 0.0\npitch_deg = -80.0\nyaw_deg = 5.0\n"
    )
    cam = load_camera(p)
    assert cam.fx == 500.0 and cam.fy is None and cam.cy == 240.5
    assert cam.mount.kind == "fixed" and cam.mount.pitch_deg == -80.0
    assert len(cam.distortion) == 5


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        ("[detection]\nmin_diameter_m = -1.0\n", "detection.min_diameter_m", "[0.02, 50.0]"),
        ("[detection]\nindex = 'ndvi'\n", "detection.index", "'exg'"),
        ("[tracking]\nmin_hits = 2.5\n", "tracking.min_hits", "an integer"),
        ("[tracking]\nmin_hits = true\n", "tracking.min_hits", "an integer"),
        ("[survey]\nsmall_max_m = 3.0\n", "survey.young_max_m", "> small_max_m"),
        ("[output]\nformats = ['shp']\n", "output.formats[0]", "'geojson'"),
        ("[geolocation]\nground = 'constant'\n", "geolocation.ground_alt_amsl_m", "a value"),
        ("[detection]\nmin_diameter_m = 'big'\n", "detection.min_diameter_m", "a number"),
    ],
)
def test_bad_values_name_file_key_and_what_is_allowed(tmp_path, text, key, fragment):
    p = tmp_path / "preset.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_settings(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(p) in msg and f"'{key}'" in msg and fragment in msg


def test_unknown_key_is_named_with_the_allowed_ones(tmp_path):
    p = tmp_path / "preset.toml"
    p.write_text("[tracking]\nmax_skiped = 3\n")
    with pytest.raises(ConfigError) as exc:
        load_settings(p)
    assert "unknown key 'tracking.max_skiped'" in str(exc.value)
    assert "max_skipped" in str(exc.value)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(InputFileError):
        load_settings(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[detection\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_settings(bad)
    with pytest.raises(InputFileError, match="is a directory"):
        load_settings(tmp_path)


def test_camera_needs_exactly_one_intrinsics_form():
    with pytest.raises(ConfigError, match="hfov_deg or fx"):
        CameraConfig(width=640, height=480)
    with pytest.raises(ConfigError, match="not both"):
        CameraConfig(width=640, height=480, hfov_deg=60.0, fx=500.0)
    with pytest.raises(ConfigError, match="camera.mount"):
        from_mapping(
            CameraConfig,
            {"width": 64, "height": 48, "hfov_deg": 60.0, "mount": "side"},
            source="c.toml",
            prefix="camera.",
        )


def test_camera_profile_file_must_hold_one_camera_table(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[lens]\nwidth = 1\n")
    with pytest.raises(ConfigError, match="one \\[camera\\] table"):
        load_camera(p)


def test_constructing_by_hand_validates_too():
    with pytest.raises(ConfigError):
        DetectionConfig(work_scale=0.0)
    with pytest.raises(ConfigError):
        TrackingConfig(motion="magic")  # type: ignore[arg-type]
    assert DetectionConfig(min_diameter_m=1).min_diameter_m == 1.0  # ints become floats


@given(
    min_d=st.floats(0.05, 5.0),
    span=st.floats(0.1, 20.0),
    hits=st.integers(1, 50),
    motion=st.sampled_from(["telemetry", "image", "both", "none"]),
    small=st.floats(0.1, 3.0),
)
def test_settings_toml_round_trip(min_d, span, hits, motion, small):
    s = Settings(
        detection=DetectionConfig(min_diameter_m=min_d, max_diameter_m=min_d + span),
        tracking=TrackingConfig(min_hits=hits, motion=motion),
        survey=SurveyConfig(small_max_m=small, young_max_m=small + 1.0),
    )
    back = from_mapping(Settings, tomllib.loads(to_toml(s)), source="round trip")
    assert back == s


def test_settings_are_frozen():
    s = Settings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.detection = DetectionConfig()  # type: ignore[misc]


def test_cover_margin_is_resolved_for_a_video_by_its_height_filter():
    from fieldcount.config import VIDEO_COVER_MARGIN, DetectionConfig, Settings, SurveyConfig

    assert Settings().detection.cover_margin is None  # stills: the cover's upper edge
    assert Settings().for_video().detection.cover_margin == VIDEO_COVER_MARGIN
    for survey in (SurveyConfig(min_height_m=None), SurveyConfig(parallax_height=False)):
        assert Settings(survey=survey).for_video().detection.cover_margin == 0.0
    chosen = Settings(detection=DetectionConfig(cover_margin=0.2))
    assert chosen.for_video() is chosen
