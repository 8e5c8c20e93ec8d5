"""The pure-core rule, exactly: the core (grid, planners, tracker, the collision layer,
safety, health, follower, evasion, the vehicle model, pose/scan sync, mission geometry and plans) does no I/O and imports no process, link, device, sim, logging or
plotting library.  The one exception is the numeric accelerator: numba, imported only by
``iaco_onboard.planners.colony_jit`` and only when a compiled solve runs (never at import),
with the plain-numpy engine taking over when numba is missing.  No core module but the
planners (their wall-time budget) reads a clock."""

import ast
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PKG = REPO / "iaco_onboard"
CORE = ["grid.py", "vehicle.py", "sync.py", "mission.py", "plans.py", "tracker.py", "scan_obstacles.py", "track_route.py", "link_rates.py", "cycle.py", "motion.py", "safety.py", "health.py", "follower.py", "evasion.py",
        *(f"collision/{p.name}" for p in sorted((PKG / "collision").glob("*.py"))),
        *(f"planners/{p.name}" for p in sorted((PKG / "planners").glob("*.py")))]
#: never imported by a core module (third-party: links, sim, logging/plotting, YAML).
FORBIDDEN = ("pymavlink", "can", "cantools", "serial", "pybullet", "rerun", "matplotlib", "yaml")
#: stdlib modules of I/O, processes, threads, devices and the environment.
FORBIDDEN_STDLIB = ("os", "sys", "io", "pathlib", "shutil", "tempfile", "socket", "select", "selectors",
                    "subprocess", "multiprocessing", "threading", "concurrent", "asyncio", "signal",
                    "logging", "ctypes", "mmap", "pickle", "json", "urllib", "http")
ACCELERATOR = "numba"            # and whatever numba itself imports
ACCELERATOR_MODULE = "planners/colony_jit.py"

IMPORT_CORE = (
    "import iaco_onboard.grid, iaco_onboard.planners.base, iaco_onboard.planners.astar\n"
    "import iaco_onboard.planners.colony, iaco_onboard.planners.iaco, iaco_onboard.planners.aco\n"
    "import iaco_onboard.planners.smoothing, iaco_onboard.planners.accel\n"
    "import iaco_onboard.tracker, iaco_onboard.motion, iaco_onboard.safety\n"
    + "".join(f"import iaco_onboard.collision.{p.stem}\n" for p in sorted((PKG / "collision").glob("*.py"))
              if p.stem != "__init__") +
    "import iaco_onboard.follower, iaco_onboard.evasion, iaco_onboard.health, iaco_onboard.config\n"
    "import iaco_onboard.vehicle, iaco_onboard.sync, iaco_onboard.mission, iaco_onboard.plans\n")
PLAN = ("import numpy as np\n"
        "from iaco_onboard.grid import OccupancyGrid\n"
        "from iaco_onboard.planners import iaco\n"
        "r = iaco.plan(OccupancyGrid(np.zeros((6, 6), bool)), (0, 0), (5, 5), params=iaco.IacoParams(ants=5, iterations=3), rng=0)\n"
        "assert r.ok, r\n")


def _modules(code: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _top_imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_core_sources_import_nothing_forbidden():
    assert len(CORE) > 10
    for rel in CORE:
        mods = _top_imports(PKG / rel)
        bad = mods & set(FORBIDDEN + FORBIDDEN_STDLIB)
        assert not bad, f"{rel} imports {sorted(bad)}"
        if rel != ACCELERATOR_MODULE:
            assert ACCELERATOR not in mods, f"{rel} imports {ACCELERATOR}: only {ACCELERATOR_MODULE} may"
    assert ACCELERATOR in _top_imports(PKG / ACCELERATOR_MODULE)


def test_the_core_has_no_clock_of_its_own_but_the_planners_budget():
    """Time comes in as an argument; only a planner reads the wall clock (its time budget
    and the solve time it reports, the way OMPL's planners do), and a detour's planning
    time is measured on the clock the shell injects."""
    for rel in CORE:
        if rel.startswith("planners/"):
            continue
        clocks = _top_imports(PKG / rel) & {"time", "datetime"}
        assert not clocks, f"{rel} imports {sorted(clocks)}"


def test_core_imports_are_pure_and_the_accelerator_is_lazy():
    mods = _modules("import sys, json\n" + IMPORT_CORE + "print(json.dumps(sorted(sys.modules)))\n")
    assert "iaco_onboard.planners.iaco" in mods and "iaco_onboard.evasion" in mods and "numpy" in mods
    assert [m for m in mods if m.split(".")[0] in FORBIDDEN] == []
    assert ACCELERATOR not in mods and "iaco_onboard.planners.colony_jit" not in mods   # not at import


def test_a_compiled_solve_loads_only_the_accelerator():
    from iaco_onboard.planners import accel
    if not accel.available():
        import pytest
        pytest.skip("numba not installed: the numpy engine is the only one")
    code = ("import sys, json\n" + IMPORT_CORE + "before = set(sys.modules)\n" + PLAN +
            "print(json.dumps(sorted(set(sys.modules) - before)))\n")
    new = _modules(code)
    assert ACCELERATOR in new and "iaco_onboard.planners.colony_jit" in new
    # what numba loads by itself (it reads an optional YAML config, for one) is its business
    own = set(_modules("import sys, json\nimport numba\nprint(json.dumps(sorted(sys.modules)))\n"))
    assert [m for m in set(new) - own if m.split(".")[0] in FORBIDDEN] == []


def test_without_numba_the_numpy_engine_serves():
    code = ("import sys, json\nsys.modules['numba'] = None   # as if not installed\n" + IMPORT_CORE + PLAN +
            "from iaco_onboard.planners import accel\n"
            "assert r.extras['engine'] == 'numpy' and not accel.available()\n"
            "try:\n    accel.resolve('compiled')\nexcept ValueError as e:\n    msg = str(e)\n"
            "print(json.dumps(msg))\n")
    msg = _modules(code)
    assert "numba" in msg and "'fast'" in msg
