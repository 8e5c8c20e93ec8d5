import json
import subprocess
import sys

FORBIDDEN = ("pymavlink", "can", "pybullet", "rerun", "matplotlib", "numba", "yaml")


def test_core_imports_are_pure():
    code = (
        "import sys, json\n"
        "import iaco_onboard.grid, iaco_onboard.planners.base, iaco_onboard.planners.astar\n"
        "import iaco_onboard.planners.colony, iaco_onboard.planners.iaco, iaco_onboard.planners.aco\n"
        "import iaco_onboard.planners.smoothing\n"
        "import iaco_onboard.tracker, iaco_onboard.executive, iaco_onboard.arbiter, iaco_onboard.safety\n"
        "import iaco_onboard.follower, iaco_onboard.evasion, iaco_onboard.config\n"
        "print(json.dumps(sorted(sys.modules)))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    mods = json.loads(proc.stdout)
    assert "iaco_onboard.planners.iaco" in mods and "iaco_onboard.evasion" in mods and "numpy" in mods
    bad = [m for m in mods if m.split(".")[0] in FORBIDDEN]
    assert bad == []
