"""A service stand-in for launcher tests: dies at once with code 3."""

print("crasher dying", flush=True)
raise SystemExit(3)
