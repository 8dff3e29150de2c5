"""`python -m stair_grasp.grasp_planner`: run the grasp planner service."""

from stair_grasp.grasp_planner.service import main

if __name__ == "__main__":
    raise SystemExit(main())
