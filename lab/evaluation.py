"""`stair-grasp eval`: the floating-hand lift test on scenes of classes not used in training.

Single novel objects and clutter (more than five objects close together), drawn by the
simulator from seeds outside the training range. Per scene, several trials: each trial is a new
capture (its own sensor noise) that perception fuses, and a planner run with its own seed; the
planner's best grasp (the packaged classifier's, or --model's) is tried with the lift tester. The
random-grasp baseline tries a uniformly random candidate of the same run: same candidates, no
learning. Success rates carry Wilson 95 % intervals and sit beside the paper's numbers.

`inputs` says what the planner is given of perception's scene: all of it ("bundle": the cloud,
the camera views with their images and depth, the table plane), the cloud and the cameras'
positions ("cloud"), or the points alone ("points", what a .pcd or .ply file holds). With
`pinches`, the planner may offer pinch grasps too (grasp JSON version 2), which the lift tester
tries as pinches.

Like training, it drives the simulator and perception in-process (`lab.scenes`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from stair_grasp.grasp_planner.classifier import GraspClassifier
from stair_grasp.grasp_planner.errors import PlannerError
from stair_grasp.grasp_planner.motion import palm_matrix
from stair_grasp.grasp_planner.pipeline import Planner
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.lab.scenes import make_scene, perceive, run_scenes
from stair_grasp.simulator.lift import LiftTester
from stair_grasp.simulator.objects import NOVEL_CLASSES, TRAIN_CLASSES

log = logging.getLogger(__name__)

#: Scene seeds of evaluation start here (training's are at lab.training.TRAIN_SEED_BASE).
EVAL_SEED_BASE = 50_000
#: What the paper (and the systems named in algorithm.md) report, as success rates.
PAPER = {
    "single": {"STAIR (paper)": 0.76, "earlier STAIR": 0.70},
    "clutter": {"STAIR (paper)": 0.75, "GPD (dense clutter)": 0.93},
}
Z95 = 1.959963984540054
#: What the planner may be given of a perceived scene (see the module's docstring).
INPUTS = ("bundle", "cloud", "points")


@dataclass(frozen=True)
class EvalSettings:
    """Scenes, trials per scene, the model (None: the packaged one); classes () = the
    simulator's novel classes less any the model was trained on."""

    single_scenes: int = 26
    clutter_scenes: int = 10
    trials: int = 4
    classes: tuple[str, ...] = ()
    seed: int = 0
    workers: int = 2
    model: str | None = None
    arm: bool = False  # candidates planned with the arm's IK and collision checks, as on the robot
    inputs: str = "bundle"  # one of INPUTS
    pinches: bool = False  # the planner offers pinch grasps too

    def __post_init__(self) -> None:
        if self.single_scenes < 0 or self.clutter_scenes < 0 or self.trials < 1:
            raise ValueError("scene counts must be >= 0 and trials >= 1")
        if self.single_scenes + self.clutter_scenes == 0:
            raise ValueError("nothing to evaluate: no scenes")
        if self.workers < 1:
            raise ValueError("workers must be >= 1")
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs must be one of {INPUTS}, not {self.inputs!r}")


@dataclass(frozen=True)
class Trial:
    """One trial: the planner's grasp and the random baseline's on the same capture."""

    scene_seed: int
    kind: str
    objects: tuple[str, ...]
    candidates: int
    planner_success: bool
    planner_reason: str
    planner_score: float
    random_success: bool
    random_reason: str
    object_classes: tuple[str, ...] = ()  # the classes of `objects`, in order
    planner_pinch: bool = False  # the planner's grasp was a pinch
    planner_object: str | None = None  # the object the planner's grasp touched most, if any


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (0, 1 with no trials)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def given(scene: SceneInput, inputs: str) -> SceneInput:
    """What the planner is given of a perceived scene (one of INPUTS)."""
    if inputs == "cloud":
        return replace(scene, views=())
    if inputs == "points":
        return replace(scene, views=(), viewpoints=np.zeros((0, 3)), table_plane=None)
    return scene


def evaluate_scene(seed: int, clutter: bool, classes: Sequence[str], trials: int,
                   model: str | None, arm: bool = False, inputs: str = "bundle",
                   pinches: bool = False) -> list[Trial]:  # fmt: skip
    """All trials of one scene (arm: plan with the arm's IK and collision checks; inputs: what
    the planner is given, one of INPUTS; pinches: pinch grasps offered too); none if the scene
    cannot be laid."""
    scene = make_scene(seed, clutter, classes)
    if scene is None:
        return []
    names = tuple(p.obj.name for p in scene.objects)
    classes_of = tuple(p.obj.class_name for p in scene.objects)
    kind = "clutter" if clutter else "single"
    scorer = GraspClassifier.load(model)
    tester = LiftTester(scene)
    rng = np.random.default_rng(seed)
    out = []
    for t, cloud in enumerate(perceive(scene, seed, captures=trials)):
        settings = PlannerSettings(seed=seed * 100 + t)
        try:
            grasps = (
                Planner(settings, scorer=scorer)
                .plan(
                    given(cloud, inputs),
                    hand_only=not arm,
                    top_k=settings.max_candidates,
                    pinches=pinches,
                )
                .grasps
            )
        except (PlannerError, ValueError) as exc:  # a planner bug fails the trial, not the run
            log.warning("scene %d trial %d: the planner failed: %s", seed, t, exc)
            out.append(Trial(seed, kind, names, 0, False, "planner_error", 0.0, False, "no_grasp",
                             classes_of))  # fmt: skip
            continue
        if not grasps:
            out.append(Trial(seed, kind, names, 0, False, "no_grasp", 0.0, False, "no_grasp",
                             classes_of))  # fmt: skip
            continue
        best, other = grasps[0], grasps[int(rng.integers(len(grasps)))]
        mine = tester.trial(palm_matrix(best), best.spread, best.preshape, best.descent)
        rand = tester.trial(palm_matrix(other), other.spread, other.preshape, other.descent)
        out.append(
            Trial(
                seed,
                kind,
                names,
                len(grasps),
                mine.success,
                mine.reason,
                best.score,
                rand.success,
                rand.reason,
                classes_of,
                best.descent > 0.0,
                mine.object_name,
            )
        )
    return out


def _scene_job(
    job: tuple[int, bool, tuple[str, ...], int, str | None, bool, str, bool],
) -> list[Trial]:
    logging.basicConfig(level=logging.WARNING)
    return evaluate_scene(*job)


def _rate(successes: int, n: int) -> dict[str, Any]:
    lo, hi = wilson(successes, n)
    return {"successes": successes, "trials": n, "rate": successes / n if n else 0.0,
            "ci95": [lo, hi]}  # fmt: skip


def summarise(trials: Sequence[Trial]) -> dict[str, Any]:
    """Per kind (single, clutter): planner and random-baseline success with Wilson intervals;
    single objects also by class."""
    out: dict[str, Any] = {}
    for kind in ("single", "clutter"):
        rows = [t for t in trials if t.kind == kind]
        if not rows:
            continue
        reasons: dict[str, int] = {}
        for t in rows:
            reasons[t.planner_reason] = reasons.get(t.planner_reason, 0) + 1
        out[kind] = {
            "scenes": len({t.scene_seed for t in rows}),
            "planner": _rate(sum(t.planner_success for t in rows), len(rows)),
            "random": _rate(sum(t.random_success for t in rows), len(rows)),
            "planner_outcomes": reasons,
            "paper": PAPER[kind],
        }
        pinched = [t for t in rows if t.planner_pinch]
        if pinched:
            out[kind]["pinches"] = _rate(sum(t.planner_success for t in pinched), len(pinched))
        if kind == "single":
            out[kind]["by_class"] = _by_class(rows)
    return out


def _by_class(rows: Sequence[Trial]) -> dict[str, dict[str, Any]]:
    """The planner's success per class of the scenes' single objects, worst first."""
    counts: dict[str, list[int]] = {}
    for t in rows:
        if t.object_classes:
            tally = counts.setdefault(t.object_classes[0], [0, 0])
            tally[0] += t.planner_success
            tally[1] += 1
    rates = {cls: _rate(k, n) for cls, (k, n) in counts.items()}
    return dict(sorted(rates.items(), key=lambda item: (item[1]["rate"], item[0])))


def evaluate(settings: EvalSettings) -> dict[str, Any]:
    """Run every scene's trials; the summary, the settings and every trial (JSON-ready)."""
    model = None if settings.model is None else str(Path(settings.model))
    loaded = GraspClassifier.load(model)  # a missing or refused model fails here, not in workers
    trained_on = set(TRAIN_CLASSES) | set(loaded.report.get("settings", {}).get("classes", ()))
    if settings.pinches:
        pinch = GraspClassifier.load(None, primitive="pinch")
        trained_on |= set(pinch.report.get("settings", {}).get("classes", ()))
    classes = settings.classes or tuple(c for c in NOVEL_CLASSES if c not in trained_on)
    if not classes or set(classes) & trained_on:
        raise ValueError(f"evaluation classes must not be training classes {sorted(trained_on)}")
    jobs = [
        (EVAL_SEED_BASE + settings.seed * 1000 + k, k >= settings.single_scenes,
         tuple(classes), settings.trials, model, settings.arm, settings.inputs, settings.pinches)
        for k in range(settings.single_scenes + settings.clutter_scenes)
    ]  # fmt: skip
    per_scene = run_scenes(jobs, _scene_job, settings.workers)
    trials = [t for scene in per_scene for t in scene]
    return {
        "summary": summarise(trials),
        "settings": {**asdict(settings), "classes": list(classes)},
        "unlaid": [job[0] for job, scene in zip(jobs, per_scene, strict=True) if not scene],
        "trials": [asdict(t) for t in trials],
    }


def format_report(result: dict[str, Any]) -> str:
    """The summary as a table a person reads."""
    lines = [
        f"{'scenes':<8} {'trials':>6}  {'planner (95% CI)':<24} {'random grasp (95% CI)':<24} paper"
    ]
    for kind, row in result["summary"].items():
        p, r = row["planner"], row["random"]
        paper = ", ".join(f"{k} {v:.0%}" for k, v in row["paper"].items())
        lines.append(f"{kind:<8} {p['trials']:>6}  {_cell(p):<24} {_cell(r):<24} {paper}")
    for kind, row in result["summary"].items():
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(row["planner_outcomes"].items()))
        lines.append(f"{kind} planner outcomes: {outcomes}")
        if "pinches" in row:
            p = row["pinches"]
            lines.append(
                f"{kind}: the planner chose {p['trials']} pinches, {p['successes']} lifted"
            )
    by_class = result["summary"].get("single", {}).get("by_class", {})
    if by_class:
        cells = (f"{c} {r['successes']}/{r['trials']}" for c, r in by_class.items())
        lines.append(f"single objects by class: {', '.join(cells)}")
    if result.get("unlaid"):
        seeds = ", ".join(map(str, result["unlaid"]))
        lines.append(f"scenes that could not be laid, left out: {seeds}")
    return "\n".join(lines)


def _cell(rate: dict[str, Any]) -> str:
    lo, hi = rate["ci95"]
    return f"{rate['rate']:.1%} [{lo:.1%}, {hi:.1%}]"
