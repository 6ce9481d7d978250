"""The benchmark instance folders scripts/pogema_instances.py writes: files named KIND-AGENTS-SEED, grouped in cells."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path


def instance_cells(folder: str, suffix: str, cells: str | None = None) -> dict[tuple[str, int], list[Path]]:
    """The ``KIND-AGENTS-SEED<suffix>`` files of ``folder`` by (kind, agents), sorted by name; ``cells``
    (``KIND:AGENTS,...``) keeps only those cells."""
    name = re.compile(rf"^(?P<kind>[a-z]+)-(?P<agents>\d+)-(?P<seed>\d+){re.escape(suffix)}$")
    found: dict[tuple[str, int], list[Path]] = defaultdict(list)
    for f in sorted(Path(folder).glob(f"*{suffix}")):
        m = name.match(f.name)
        if m:
            found[(m["kind"], int(m["agents"]))].append(f)
    if cells:
        wanted = {(k, int(a)) for k, a in (c.split(":") for c in cells.split(","))}
        found = {c: fs for c, fs in found.items() if c in wanted}
    return dict(found)


def instance_seed(path: Path) -> int:
    """The SEED of a ``KIND-AGENTS-SEED...`` file."""
    return int(path.name.split(".")[0].split("-")[2])
