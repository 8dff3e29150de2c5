"""A service stand-in for launcher tests: leaves a grandchild running, records both pids."""

import os
import subprocess
import time
from pathlib import Path

child = subprocess.Popen(["sleep", "300"])
with open(Path(os.environ["STAIR_DATA_DIR"]) / "sleeper.pids", "a") as f:
    f.write(f"{os.getpid()} {child.pid}\n")
print("sleeper up", flush=True)
time.sleep(300)
