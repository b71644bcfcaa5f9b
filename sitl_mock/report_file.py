"""Writing landing results to a report file (the mock's and the side-car's ``--report``): a JSON array,
replaced atomically (written beside, then renamed), so a reader never sees half a file."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

from sitl_mock.result import LandingResult

log = logging.getLogger(__name__)


def write_results(path: Path, results: Sequence[LandingResult]) -> bool:
    """Write ``results`` to ``path``; False (logged, never raised: a full disk must not stop the vehicle or
    the camera) when it cannot be written."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps([r.to_json() for r in results], indent=2) + "\n", encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        log.error("cannot write the report %s: %s", path, exc)
        return False
    return True
