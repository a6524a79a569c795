import sys
from pathlib import Path

# Reuse the scripted autopilot of the mission-protocol tests (tests/mission_protocol/mp_fakes.py).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "mission_protocol"))
