"""Where the package finds Gym's model files."""

from __future__ import annotations

from pathlib import Path


def directory() -> str | None:
    """The package's copy of Gym's MJCF files, if the wheel has one.

    ``$ANF_ASSETS`` overrides it (the native module reads it), and without either the native
    module looks in the anf checkout it was built from.
    """
    folder = Path(__file__).resolve().parent / "assets"
    return str(folder) if (folder / "half_cheetah.xml").is_file() else None
