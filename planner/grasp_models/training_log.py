"""A training run's log.csv, one row an epoch. The file is opened for each row, never held: a checkout or a
stash that replaces the file under a running job loses nothing after it (a held handle kept writing into
the replaced file, and a run lost 16 epochs of rows that way)."""

from __future__ import annotations

import csv
from pathlib import Path


def append_row(path: Path, row: dict) -> None:
    """Append `row` to the CSV at `path`, writing the header (the row's keys) when the file is new."""
    new = not path.is_file()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)
