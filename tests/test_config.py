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


def test_default_yaml_is_generated_from_the_models(monkeypatch):
    """The models are the one source of the defaults: config/default.yaml is their generated,
    commented copy (`slam config-defaults`), and loading with no file gives the models' defaults
    (without $SLAM_CONFIG, which a test session's --slam-set uses)."""
    import yaml

    from slam.config import DEFAULT_CONFIG, ENV_CONFIG, SlamConfig, ToolsConfig, defaults_yaml, load_tools_config

    monkeypatch.delenv(ENV_CONFIG, raising=False)

    assert DEFAULT_CONFIG.read_text() == defaults_yaml(), "config/default.yaml is stale: slam config-defaults > config/default.yaml"
    assert load_config() == SlamConfig() and load_tools_config() == ToolsConfig()
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())  # the generated file is itself a valid config
    assert load_config([DEFAULT_CONFIG]) == SlamConfig() and data["semantics"]["tracking"]["window_frames"] == 15


def test_run_and_tool_sections_are_separate_trees(tmp_path):
    """A file may hold both; a run's configuration (config.yaml of every run) has none of the
    tools' sections, and each loader checks the whole file (a typo in a tool section fails a run)."""
    from slam.config import load_configs, load_tools_config

    f = tmp_path / "both.yaml"
    f.write_text("synth: {frames: 40}\nevaluation: {association_max_dt_s: 0.01}\nsemantics: {tracking: {window_frames: 5}}\n")
    cfg, tools = load_configs([f])
    assert cfg.semantics.tracking.window_frames == 5 and tools.synth.frames == 40
    assert tools.evaluation.association_max_dt_s == 0.01 and load_tools_config([f]) == tools
    assert not {"synth", "evaluation", "training", "benchmarks"} & set(yaml_sections(dump_config(cfg)))
    bad = tmp_path / "typo.yaml"
    bad.write_text("synth: {frame: 40}\n")
    with pytest.raises(InputError, match="synth.frame"):
        load_config([bad])
    old = tmp_path / "old.yaml"
    old.write_text("semantics: {track_window_frames: 5}\n")  # a key of the flat semantics section before the split
    with pytest.raises(InputError, match=r"semantics.track_window_frames' \(now 'semantics.tracking.window_frames'\)"):
        load_config([old])


def yaml_sections(text: str) -> list[str]:
    import yaml

    return list(yaml.safe_load(text))


def test_slam_config_environment_files_come_before_the_command_files(tmp_path, monkeypatch):
    from slam.config import ENV_CONFIG

    base, mine = tmp_path / "machine.yaml", tmp_path / "mine.yaml"
    base.write_text("features: {max_features: 900, fast_threshold: 15}\n")
    mine.write_text("features: {max_features: 800}\n")
    monkeypatch.setenv(ENV_CONFIG, str(base))
    cfg = load_config([mine])
    assert (cfg.features.max_features, cfg.features.fast_threshold) == (800, 15)
    monkeypatch.setenv(ENV_CONFIG, str(tmp_path / "absent.yaml"))
    with pytest.raises(InputError, match="absent.yaml"):
        load_config()
