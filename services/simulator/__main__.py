"""`python -m stair_grasp.simulator`: run the simulator service."""

from stair_grasp.simulator.service import main

if __name__ == "__main__":
    raise SystemExit(main())
