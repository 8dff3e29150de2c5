"""`stair-grasp label-noise`: how repeatable `train`'s label is, so how accurate a classifier of
it can be.

A label is the majority of 1 + K lift tests: one at the grasp's pose, which is deterministic,
and K at poses jittered by the error of executing it (`training.perturbed`), which are not. So
one grasp can be labelled either way, and no classifier is right against every labelling.
On random candidates of training-class scenes (`training.candidates_to_label`, as `train`
samples them), each grasp is tested at its pose and at `draws` jittered poses. The share p of the
jittered ones that lifted estimates its chance; with the exact outcome it gives q, the chance
that a labelling calls the grasp a success (`label_probability`). From the q of all grasps:

- agreement: how often two independent labellings of the same grasp agree;
- ceiling: the balanced accuracy (the measure of `train`'s balanced cross-validation) of the
  best classifier that knew every grasp's q, scored against one labelling (`balanced_ceiling`).

With `physics_draws` > 0 the scene is also tested as `physics_draws` worlds whose objects have
the same shapes and settled poses but a fresh draw of their class's mass and friction
(`objects.redraw_physics`), which no camera sees: q is then the mean over the worlds, and the
ceiling that of a classifier that sees the geometry alone.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import binom

from stair_grasp.grasp_planner.motion import palm_matrix
from stair_grasp.lab.scenes import make_scene, perceive, run_scenes
from stair_grasp.lab.training import DEFAULT_CLASSES, candidates_to_label, perturbed
from stair_grasp.simulator.lift import LiftTester
from stair_grasp.simulator.objects import redraw_physics
from stair_grasp.simulator.scenes import Scene

log = logging.getLogger(__name__)

#: Scene seeds of this measurement start here (apart from training's, mining's, evaluation's).
NOISE_SEED_BASE = 45_000
#: The report's shares (`summarise`), each in [0, 1].
RATES = ("label_success_rate", "exact_success_rate", "uncertain_share", "agreement", "ceiling")


@dataclass(frozen=True)
class NoiseSettings:
    """How many grasps are tested, and how `train` labels them (`perturbations`)."""

    scenes: int = 40
    grasps_per_scene: int = 30
    draws: int = 10  # jittered trials per grasp, to estimate its chance p
    perturbations: int = 2  # train's: the label is the majority of 1 + perturbations trials
    clutter_fraction: float = 0.25
    physics_draws: int = 0  # worlds of re-drawn masses and frictions beside the scene's own
    workers: int = 2

    def __post_init__(self) -> None:
        if min(self.scenes, self.grasps_per_scene, self.draws, self.workers) < 1:
            raise ValueError("scenes, grasps_per_scene, draws and workers must be >= 1")
        if self.physics_draws < 0:
            raise ValueError("physics_draws must be >= 0")
        if self.perturbations < 0 or self.perturbations % 2:
            raise ValueError("perturbations must be an even number >= 0 (the vote needs no ties)")
        if not 0.0 <= self.clutter_fraction <= 1.0:
            raise ValueError("clutter_fraction must be in [0, 1]")


def label_probability(exact: np.ndarray, p: np.ndarray, perturbations: int) -> np.ndarray:
    """The chance (G,) that the majority of the exact outcome (G,) and `perturbations` jittered
    trials, each lifting with chance p (G,), is a success."""
    e = np.asarray(exact, dtype=int)
    # successes s among the jittered trials win the vote when 2 (e + s) > 1 + perturbations
    needed = np.floor((1 + perturbations) / 2 - e)  # s must exceed this
    q: np.ndarray = binom.sf(needed, perturbations, np.asarray(p, dtype=float))
    return q


def agreement(q: np.ndarray) -> float:
    """How often two independent labellings agree, for grasps labelled 1 with chances q."""
    q = np.asarray(q, dtype=float)
    return float(np.mean(q**2 + (1.0 - q) ** 2))


def balanced_ceiling(q: np.ndarray) -> float:
    """The expected balanced accuracy, against one labelling, of the best classifier that calls
    a grasp a success when its q passes a threshold (the best threshold)."""
    q = np.sort(np.asarray(q, dtype=float))[::-1]
    positives, negatives = q.sum(), (1.0 - q).sum()
    if positives == 0.0 or negatives == 0.0:
        return 1.0
    # calling the k grasps of highest q successes, k = 0..G
    caught = np.concatenate([[0.0], np.cumsum(q)]) / positives
    spared = 1.0 - np.concatenate([[0.0], np.cumsum(1.0 - q)]) / negatives
    return float(np.max((caught + spared) / 2.0))


def lift_scene(
    seed: int, clutter: bool, grasps: int, draws: int, physics_draws: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Up to `grasps` random candidates of one training-class scene, in the scene's own world
    and `physics_draws` worlds of re-drawn physics: the exact outcomes (G, W) and the shares
    (G, W) of `draws` jittered trials that lifted; empty if the scene cannot be laid."""
    worlds = 1 + physics_draws
    scene = make_scene(seed, clutter, DEFAULT_CLASSES)
    if scene is None:
        return np.zeros((0, worlds), dtype=bool), np.zeros((0, worlds))
    (cloud,) = perceive(scene, seed)
    _, chosen = candidates_to_label(cloud, seed, grasps, ranker=None)
    rng = np.random.default_rng(seed)
    exact = np.zeros((len(chosen), worlds), dtype=bool)
    share = np.zeros((len(chosen), worlds))
    for w in range(worlds):
        tester = LiftTester(scene if w == 0 else _redrawn(scene, rng))
        for i, g in enumerate(chosen):
            palm = palm_matrix(g)
            exact[i, w] = tester.trial(palm, g.spread, g.preshape).success
            jittered = (perturbed(palm, rng) for _ in range(draws))
            share[i, w] = np.mean([tester.trial(p, g.spread, g.preshape).success for p in jittered])
    return exact, share


def _redrawn(scene: Scene, rng: np.random.Generator) -> Scene:
    """The scene with every object's mass and friction drawn anew from its class."""
    objects = tuple(replace(p, obj=redraw_physics(p.obj, rng)) for p in scene.objects)
    return replace(scene, objects=objects)


def _scene_job(job: tuple[int, bool, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    logging.basicConfig(level=logging.WARNING)
    return lift_scene(*job)


def summarise(exact: np.ndarray, share: np.ndarray, perturbations: int) -> dict[str, float]:
    """The report of the tested grasps' exact outcomes and jittered shares, (G,) or (G, W) for
    W worlds (a grasp's q is its mean over them)."""
    if len(exact) == 0:
        return {"grasps": 0, **dict.fromkeys(RATES, 0.0)}
    exact = np.asarray(exact, dtype=bool).reshape(len(exact), -1)
    share = np.asarray(share, dtype=float).reshape(exact.shape)
    q = label_probability(exact, share, perturbations).mean(axis=1)
    jittered = share.mean(axis=1)
    return {
        "grasps": len(q),
        "label_success_rate": float(q.mean()),
        "exact_success_rate": float(np.mean(exact)),
        "uncertain_share": float(np.mean((jittered > 0) & (jittered < 1))),
        "agreement": agreement(q),
        "ceiling": balanced_ceiling(q),
    }


def measure(settings: NoiseSettings) -> dict[str, float]:
    """Test the scenes (NOISE_SEED_BASE on, the first `clutter_fraction` clutter) and report."""
    n_clutter = round(settings.scenes * settings.clutter_fraction)
    jobs = [
        (
            NOISE_SEED_BASE + k,
            k < n_clutter,
            settings.grasps_per_scene,
            settings.draws,
            settings.physics_draws,
        )
        for k in range(settings.scenes)
    ]
    results: Sequence[tuple[np.ndarray, np.ndarray]] = run_scenes(
        jobs, _scene_job, settings.workers
    )
    exact = np.concatenate([r[0] for r in results])
    share = np.concatenate([r[1] for r in results])
    report = summarise(exact, share, settings.perturbations)
    return {"scenes": settings.scenes, "physics_draws": settings.physics_draws, **report}
