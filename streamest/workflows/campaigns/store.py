"""A campaign's results on disk, one JSON file per task under its key: written whole (temporary
file, then rename), so a campaign killed at any moment leaves only complete results, and a
restart finds exactly what is still missing."""

from __future__ import annotations

import json
import os
from pathlib import Path


class Store:
    """DIR/results/<key>.json for finished tasks, DIR/failed/<key>.json for the latest failure."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.results = self.folder / "results"
        self.failed = self.folder / "failed"
        self.results.mkdir(parents=True, exist_ok=True)
        self.failed.mkdir(parents=True, exist_ok=True)

    def done(self) -> set[str]:
        """Keys with a stored result."""
        return {p.stem for p in self.results.glob("*.json")}

    def get(self, key: str) -> dict:
        """A stored result (a failure if the task's latest run failed and has no result)."""
        p = self.results / f"{key}.json"
        return json.loads((p if p.is_file() else self.failed / f"{key}.json").read_text())

    def put(self, result: dict) -> None:
        """Store a task's result (or its failure) under its key, atomically."""
        key = result["key"]
        target = (self.failed if "error" in result else self.results) / f"{key}.json"
        tmp = target.with_suffix(".json.part")
        tmp.write_text(json.dumps(result, indent=1))
        os.replace(tmp, target)
        if "error" not in result:
            (self.failed / f"{key}.json").unlink(missing_ok=True)

    def write_json(self, name: str, data: object) -> Path:
        """A campaign-level file (manifest, summary) in the folder, atomically."""
        target = self.folder / name
        tmp = target.with_suffix(target.suffix + ".part")
        tmp.write_text(json.dumps(data, indent=1, default=str))
        os.replace(tmp, target)
        return target
