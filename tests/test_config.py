"""Configuration: defaults, files, --set overrides and errors that name the key."""

from __future__ import annotations

import pytest

from slam.config import CONFIG_DIR, dump_config, load_config, reference_table
from slam.errors import InputError


def test_defaults_load_and_round_trip(tmp_path):
    cfg = load_config()
    assert cfg.source.sync_tolerance_s == pytest.approx(0.02)
    assert cfg.camera is None
    f = tmp_path / "used.yaml"
    f.write_text(dump_config(cfg))
    assert load_config([f]) == cfg


def test_sensor_file_and_set_override():
    cfg = load_config(["7scenes.yaml"], ["source.sync_tolerance_s=0.005", "source.max_frames=12"])
    assert cfg.camera is not None and cfg.camera.fx == 585.0
    assert cfg.source.sync_tolerance_s == pytest.approx(0.005)
    assert cfg.source.max_frames == 12


def test_sevenscenes_folders_get_their_sensor_file(redkitchen, tmp_path):
    """config/7scenes.yaml (depth camera 575.8 px, colour camera 525.505 px) under --config files and --set."""
    from slam.sources import load_source_config, sensor_config_files

    assert sensor_config_files(redkitchen) == [CONFIG_DIR / "7scenes.yaml"]
    assert sensor_config_files(tmp_path) == [] and sensor_config_files(tmp_path / "x.bag") == []
    cfg = load_source_config(redkitchen)
    assert (cfg.source.sevenscenes_depth_focal_px, cfg.source.sevenscenes_colour_focal_px) == (575.8, 525.505)
    assert cfg.features.colour_focal_scale == 1.0  # the source's two cameras set it (with_source_colour_camera)
    assert load_source_config(tmp_path).source.sevenscenes_colour_focal_px is None
    mine = tmp_path / "mine.yaml"
    mine.write_text("features: {colour_focal_scale: 0.91}\n")
    assert load_source_config(redkitchen, [mine]).features.colour_focal_scale == 0.91
    assert load_source_config(redkitchen, [mine], ["features.colour_focal_scale=1.0"]).features.colour_focal_scale == 1.0


def test_every_sensor_file_is_valid():
    for name in ("7scenes", "kinect", "tum-freiburg1", "tum-freiburg2", "tum-freiburg3"):
        cfg = load_config([CONFIG_DIR / f"{name}.yaml"])
        assert cfg.camera is not None and cfg.camera.width == 640 and cfg.camera.height == 480


def test_unknown_key_in_file_is_named(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("source:\n  sync_tolerance: 0.1\n")
    with pytest.raises(InputError) as e:
        load_config([f])
    assert str(f) in str(e.value) and "source.sync_tolerance" in str(e.value)


def test_wrong_type_and_range_are_named(tmp_path):
    with pytest.raises(InputError, match=r"source\.sync_tolerance_s"):
        load_config(overrides=["source.sync_tolerance_s=-1"])
    with pytest.raises(InputError, match=r"source\.max_frames"):
        load_config(overrides=["source.max_frames=many"])
    with pytest.raises(InputError, match=r"unknown key 'nosuch'"):
        load_config(overrides=["nosuch.key=1"])
    with pytest.raises(InputError, match="section.key=value"):
        load_config(overrides=["source.max_frames"])


def test_bad_yaml_and_missing_file(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("source: [unclosed\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_config([f])
    with pytest.raises(InputError, match="does not exist"):
        load_config([tmp_path / "absent.yaml"])
    g = tmp_path / "list.yaml"
    g.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="mapping"):
        load_config([g])


def test_yaml_is_loaded_safely(tmp_path):
    f = tmp_path / "evil.yaml"
    f.write_text("source: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_config([f])


def test_reference_table_lists_every_key_with_a_description():
    rows = reference_table()
    keys = {k for k, _, _ in rows}
    assert "source.sync_tolerance_s" in keys
    assert all(desc for _, _, desc in rows), [k for k, _, d in rows if not d]


def test_yaml_defaults_equal_the_models():
    """Every default lives twice, as a pydantic Field default (slam/config.py) and in
    config/default.yaml with its unit comment: both must hold every key and agree on its value
    (a key changed in one place only would make `load_config()` and a model built in code differ)."""
    import yaml
    from pydantic import BaseModel

    from slam.config import DEFAULT_CONFIG, SlamConfig

    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    problems: list[str] = []

    def walk(model, section: dict, prefix: str) -> None:
        extra = set(section) - set(model.model_fields)
        problems.extend(f"{prefix}{k}: in default.yaml, not in the model" for k in sorted(extra))
        for name, field in model.model_fields.items():
            key = prefix + name
            if isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
                walk(field.annotation, section.get(name) or {}, key + ".")
            elif name not in section:
                problems.append(f"{key}: missing from default.yaml")
            else:
                default, value = field.get_default(call_default_factory=True), section[name]
                default = list(default) if isinstance(default, tuple) else default
                if isinstance(default, float) and isinstance(value, (int, float)):
                    same = abs(default - value) <= 1e-12 * max(1.0, abs(default))
                else:
                    same = default == value
                if not same:
                    problems.append(f"{key}: model {default!r}, default.yaml {value!r}")

    walk(SlamConfig, data, "")
    assert problems == [], problems
