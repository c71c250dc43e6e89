"""The scenes shipped with sojo (`cases/scenes/*.toml`), addressable by name."""
from __future__ import annotations

import pathlib

from .validation import SceneError, suggest

SCENES = pathlib.Path(__file__).resolve().parent / "scenes"


def bundled_scenes() -> dict[str, pathlib.Path]:
    return {p.stem: p for p in sorted(SCENES.glob("*.toml"))}


def resolve(arg: str) -> pathlib.Path:
    """A path to a scene file, or the name of a bundled scene. A folder is never a scene:
    `sojo run plant --out plant` leaves a folder `plant` beside the user, and the next
    `sojo run plant` there means the bundled scene."""
    path = pathlib.Path(arg)
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise SceneError(f"scene file {arg!r} "
                             + ("is a folder" if path.is_dir() else "does not exist"))
        return path
    scenes = bundled_scenes()
    if arg in scenes:
        return scenes[arg]
    what = "is a folder, not a scene file (a .toml) nor" if path.is_dir() else \
        "is neither a scene file nor"
    raise SceneError(f"{arg!r} {what} a bundled scene{suggest(arg, scenes)}; bundled: "
                     + ", ".join(scenes))
