"""Put this directory on PYTHONPATH (before the checkout) to run the prototype in every
process, campaign workers included, when OCC_ON is set."""
import os
import sys

if os.environ.get("OCC_ON"):
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import occlusion_speed_prototype  # noqa: F401
