"""Shared pytest fixtures (keep generic: other test authors add theirs here)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# tests/ mirrors the package layout (tests/iaco_onboard/...); keep the real package first on
# sys.path so that ``import iaco_onboard`` never resolves to the tests directory.
if str(REPO) not in sys.path[:1]:
    sys.path.insert(0, str(REPO))


def _shared_dir() -> Path:
    env = os.environ.get("IACO_SHARED_DIR")
    return Path(env) if env else REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared data directory (env IACO_SHARED_DIR, else <repo>/../shared)."""
    d = _shared_dir()
    if not d.is_dir():
        pytest.skip(f"shared data directory {d} not found (set IACO_SHARED_DIR)")
    return d


@pytest.fixture(scope="session")
def maps_dir(shared_dir: Path) -> Path:
    """<shared>/maps: literature/ and movingai/ reference maps."""
    d = shared_dir / "maps"
    if not (d / "literature" / "INDEX.tsv").is_file():
        pytest.skip(f"reference maps not found under {d} (expected literature/INDEX.tsv)")
    return d
