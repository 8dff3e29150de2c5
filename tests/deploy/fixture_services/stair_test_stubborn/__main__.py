"""A service stand-in for launcher tests: ignores SIGTERM, so only SIGKILL stops it."""

import signal
import time

signal.signal(signal.SIGTERM, signal.SIG_IGN)
print("stubborn up", flush=True)
time.sleep(300)
