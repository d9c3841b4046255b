"""What `slam localize` does between the command line and the localisers: the source, the map
or landmarks file, the results folder (never inside what it reads)."""

from __future__ import annotations

from pathlib import Path

from slam.config import SlamConfig
from slam.maps.format import check_out_apart


def localize_command(map_: Path | None, landmarks: Path | None, bag: Path | None, dataset: Path | None,
                     out: Path, overwrite: bool, config: SlamConfig) -> str:
    from slam.pipeline.run import prepare_out_dir
    from slam.sources import open_bag, open_dataset

    source = open_bag(bag, config) if bag is not None else open_dataset(dataset, config)
    if map_ is not None:
        from slam.localize.in_map import localize_in_map
        from slam.maps import read_map, resolve_map_dir

        map_dir = resolve_map_dir(map_)
        check_out_apart(out, map_dir.parent if map_dir.name == "map" else map_dir)
        saved = read_map(map_dir)
        return localize_in_map(source, config, saved, map_dir, prepare_out_dir(out, overwrite))
    from slam.localize.landmarks import localize_from_landmarks

    check_out_apart(out, landmarks.parent if landmarks.parent != Path(".") else landmarks)
    return localize_from_landmarks(source, config, landmarks, out, overwrite)
