"""Types the package's signatures share."""

from __future__ import annotations

import os

#: A file path, as ``open`` takes it.
PathLike = str | os.PathLike[str]
