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


def _private_rerun_home() -> None:
    """Rerun keeps config and analytics under the XDG dirs: give the test session its own
    (unless the caller, e.g. ./iaco or CI, already did) with analytics disabled."""
    if os.environ.get("IACO_TEST_XDG_SET"):
        return
    import tempfile
    home = Path(tempfile.mkdtemp(prefix="iaco-test-xdg-"))
    os.environ["XDG_CONFIG_HOME"] = str(home / "config")
    os.environ["XDG_DATA_HOME"] = str(home / "data")
    os.environ["IACO_TEST_XDG_SET"] = "1"
    (home / "config").mkdir(parents=True, exist_ok=True)
    (home / "data").mkdir(parents=True, exist_ok=True)
    rerun_cli = Path(sys.executable).with_name("rerun")
    if rerun_cli.exists():
        import subprocess
        subprocess.run([str(rerun_cli), "analytics", "disable"], capture_output=True, timeout=60, check=False)


_private_rerun_home()


def _shared_dir() -> Path:
    env = os.environ.get("IACO_SHARED_DIR")
    return Path(env) if env else REPO.parent / "shared"


def _shared_maps_missing() -> str | None:
    """Why the reference maps cannot be read (None when they can): the static_* scenarios
    point at ``../shared/maps/literature`` beside the checkout, which the project does not copy."""
    d = REPO.parent / "shared" / "maps" / "literature"
    if not (d / "INDEX.tsv").is_file():
        return f"the static_* scenarios read {d}, which is not there (clone beside ../shared)"
    return None


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("needs_shared_maps") and (why := _shared_maps_missing()):
        pytest.skip(why)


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
