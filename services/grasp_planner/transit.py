"""The transit: OMPL's PRM or RRTConnect in the WAM's 7-D joint space for one hand shape.

A `FreeSpace` holds one scene's arm collision checker (hand held at one shape) as OMPL's state
validity checker; PRM keeps its roadmap between queries, RRTConnect starts afresh each time.
Paths come back shortcut (vertex reduction, rope shortcuts) with their exact start and goal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from stair_grasp.common.robot import params
from stair_grasp.grasp_planner.arm_collision import ArmCollisionChecker

ou.setLogLevel(ou.LOG_WARN)

PLANNERS = ("prm", "rrtconnect")


@dataclass(frozen=True)
class QueryTime:
    """One OMPL query: which planner, how long it took, whether it found a path."""

    planner: str
    seconds: float
    solved: bool
    milestones: int = 0


class FreeSpace:
    """The transit problem for one hand shape in one scene: checker, OMPL setup, PRM roadmap."""

    def __init__(self, checker: ArmCollisionChecker, prm_neighbors: int) -> None:
        self.checker = checker
        self.space = ob.RealVectorStateSpace(params.N_JOINTS)
        bounds = ob.RealVectorBounds(params.N_JOINTS)
        for j in range(params.N_JOINTS):
            bounds.setLow(j, float(params.WAM_LOWER[j]))
            bounds.setHigh(j, float(params.WAM_UPPER[j]))
        self.space.setBounds(bounds)
        self.prm = self._setup()
        self.prm_planner = og.PRM(self.prm.getSpaceInformation())
        self.prm_planner.setMaxNearestNeighbors(prm_neighbors)
        self.prm.setPlanner(self.prm_planner)
        self.prm_used = False

    def _setup(self) -> og.SimpleSetup:
        ss = og.SimpleSetup(self.space)
        # OMPL samples and interpolates within the bounds: only collisions are left to check.
        check = self.checker.collision_free
        ss.setStateValidityChecker(lambda s: check(np.fromiter(s[0:7], float, 7)))
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(
            self.checker.motion_resolution / self.space.getMaximumExtent()
        )
        return ss

    def solve(
        self, planner: str, start: np.ndarray, goals: np.ndarray, timeout: float
    ) -> tuple[np.ndarray | None, QueryTime]:
        """A simplified path (K, 7) from start (7,) to one of the goals (G, 7), or None."""
        if planner == "prm":
            ss = self.prm
            if self.prm_used:
                self.prm_planner.clearQuery()
            self.prm_used = True
        else:
            ss = self._setup()
            ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
        a = self.space.allocState()
        a[0:7] = [float(v) for v in start]
        goal_set = ob.GoalStates(ss.getSpaceInformation())
        for g in goals:
            b = self.space.allocState()
            b[0:7] = [float(v) for v in g]
            goal_set.addState(b)
        ss.setStartState(a)
        ss.setGoal(goal_set)
        ss.getProblemDefinition().clearSolutionPaths()  # the last query's, on a kept setup
        t0 = time.perf_counter()
        ss.solve(float(timeout))
        solved = bool(ss.haveExactSolutionPath())
        seconds = time.perf_counter() - t0
        milestones = int(self.prm_planner.milestoneCount()) if planner == "prm" else 0
        query = QueryTime(planner, seconds, solved, milestones)
        if not solved:
            return None, query
        # Shortcuts between vertices: as short as SimpleSetup's full simplification here
        # (which also smooths with B-splines) for a tenth of the checks.
        solution = ss.getSolutionPath()
        simplifier = og.PathSimplifier(ss.getSpaceInformation())
        simplifier.reduceVertices(solution)
        simplifier.ropeShortcutPath(solution)
        path = np.array([s[0:7] for s in solution.getStates()], dtype=float)
        path[0] = start
        path[-1] = goals[int(np.argmin(np.linalg.norm(goals - path[-1], axis=1)))]
        return path, query
