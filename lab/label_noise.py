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
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binom

from stair_grasp.grasp_planner.motion import palm_matrix
from stair_grasp.lab.scenes import make_scene, perceive, run_scenes
from stair_grasp.lab.training import DEFAULT_CLASSES, candidates_to_label, perturbed
from stair_grasp.simulator.errors import SceneError
from stair_grasp.simulator.lift import LiftTester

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
    workers: int = 2

    def __post_init__(self) -> None:
        if min(self.scenes, self.grasps_per_scene, self.draws, self.workers) < 1:
            raise ValueError("scenes, grasps_per_scene, draws and workers must be >= 1")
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


def lift_scene(seed: int, clutter: bool, grasps: int, draws: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to `grasps` random candidates of one training-class scene: the exact outcome (G,) and
    the share (G,) of `draws` jittered trials that lifted; empty if the scene cannot be laid."""
    try:
        scene = make_scene(seed, clutter, DEFAULT_CLASSES)
    except SceneError as exc:
        log.warning("scene %d: no scene, not measured: %s", seed, exc)
        return np.zeros(0, dtype=bool), np.zeros(0)
    (cloud,) = perceive(scene, seed)
    _, chosen = candidates_to_label(cloud, seed, grasps, ranker=None)
    rng = np.random.default_rng(seed)
    tester = LiftTester(scene)
    exact, share = [], []
    for g in chosen:
        palm = palm_matrix(g)
        exact.append(tester.trial(palm, g.spread, g.preshape).success)
        jittered = (perturbed(palm, rng) for _ in range(draws))
        share.append(
            float(np.mean([tester.trial(p, g.spread, g.preshape).success for p in jittered]))
        )
    return np.array(exact, dtype=bool), np.array(share)


def _scene_job(job: tuple[int, bool, int, int]) -> tuple[np.ndarray, np.ndarray]:
    logging.basicConfig(level=logging.WARNING)
    return lift_scene(*job)


def summarise(exact: np.ndarray, share: np.ndarray, perturbations: int) -> dict[str, float]:
    """The report of the tested grasps' exact outcomes and jittered shares."""
    if len(exact) == 0:
        return {"grasps": 0, **dict.fromkeys(RATES, 0.0)}
    q = label_probability(exact, share, perturbations)
    return {
        "grasps": len(q),
        "label_success_rate": float(q.mean()),
        "exact_success_rate": float(np.mean(exact)),
        "uncertain_share": float(np.mean((share > 0) & (share < 1))),
        "agreement": agreement(q),
        "ceiling": balanced_ceiling(q),
    }


def measure(settings: NoiseSettings) -> dict[str, float]:
    """Test the scenes (NOISE_SEED_BASE on, the first `clutter_fraction` clutter) and report."""
    n_clutter = round(settings.scenes * settings.clutter_fraction)
    jobs = [
        (NOISE_SEED_BASE + k, k < n_clutter, settings.grasps_per_scene, settings.draws)
        for k in range(settings.scenes)
    ]
    results: Sequence[tuple[np.ndarray, np.ndarray]] = run_scenes(
        jobs, _scene_job, settings.workers
    )
    exact = np.concatenate([r[0] for r in results])
    share = np.concatenate([r[1] for r in results])
    return {"scenes": settings.scenes, **summarise(exact, share, settings.perturbations)}
