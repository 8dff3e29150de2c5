"""`stair-grasp train`: label candidates in simulation, compare classifiers, write the model.

1. Scenes of the training classes (DEFAULT_CLASSES: the paper's plates, bowls and blocks, the
   simulator's TRAIN_CLASSES, and its procedural random objects, which widen the shapes the
   classifier learns from), single objects and a share of clutter, drawn from seeds.
2. Each scene is perceived as the robot perceives it (`lab.scenes.perceive`: the simulator's
   time-of-flight and stereo cameras, fused by perception into a cloud with the table plane).
3. The planner's own pipeline (hand-only: no arm IK, as for the floating hand) makes the
   collision-free candidates and their features; a random sample of them per scene is tried
   with the simulator's floating-hand lift test, and the outcome is the label. With
   `perturbations` K > 0, each grasp is also tried K times from a pose jittered by the error of
   executing it (PERTURB_SHIFT, PERTURB_TILT), and the label is the majority of the 1 + K
   outcomes: a grasp that holds only at its exact pose is labelled a failure (a robust label, as
   Dex-Net's robust grasp metrics).
4. The planner's learning (`grasp_planner.training.learn`) balances the set, compares the
   classifiers by k-fold cross-validation and refits the chosen one (`training.choose`), with its
   report.
5. With `mining_scenes` M > 0, hard examples: on M more scenes, the planner ranks its candidates
   with that first fit, as the product does, and the `mining_top` it ranks first are labelled as
   above and added to the set, which is learnt again. Random candidates teach the classifier
   to tell good grasps from bad ones; its own first choices teach it to order the best ones,
   the choice that selection makes (hard example mining, as Dex-Net and GPD retrain on their
   own mistakes).

`primitive` "pinch" labels the planner's pinch candidates instead (grasp_planner/pinch.py: the
palm moves on while the fingers close, and the lift tester does the same) and writes the pinch
classifier; the model's report names its primitive, and the planner refuses one of the other.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.grasp_planner.classifier import PRIMITIVES, GraspClassifier
from stair_grasp.grasp_planner.errors import PlannerError
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.motion import palm_matrix
from stair_grasp.grasp_planner.pipeline import Planner
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.grasp_planner.training import CLASSIFIERS, LabelledSet, learn
from stair_grasp.lab.scenes import make_scene, perceive, run_scenes
from stair_grasp.schemas import Grasp, GraspList
from stair_grasp.simulator.lift import LiftTester
from stair_grasp.simulator.objects import TRAIN_CLASSES

log = logging.getLogger(__name__)

#: The classes `train` draws scenes from unless told otherwise. The simulator's standing columns
#: are left out: with them, 10-fold accuracy fell (78.5 % against 81.3 %) and the lift test on
#: novel objects did not gain (docs/measurements.md, 2026-12-23); `--classes` takes them.
DEFAULT_CLASSES = (*TRAIN_CLASSES, "procedural")
#: Scene seeds of training start here (evaluation draws its own, from another range).
TRAIN_SEED_BASE = 10_000
#: Scene seeds of hard-example mining start here (apart from training's and evaluation's).
MINING_SEED_BASE = 30_000
#: A perturbed trial's pose error: a shift of this standard deviation along each axis (m) and a
#: rotation of this standard deviation (rad) about a random axis.
PERTURB_SHIFT = 0.004
PERTURB_TILT = np.radians(3.0)


@dataclass(frozen=True)
class TrainingSettings:
    """How much data `train` makes and how it compares classifiers."""

    scenes: int = 48
    clutter_fraction: float = 0.25  # share of the scenes that are clutter of the training classes
    grasps_per_scene: int = 50  # candidates lift-tested per scene (fewer if fewer exist)
    perturbations: int = 0  # extra trials per grasp from jittered poses (0: the exact pose only)
    mining_scenes: int = 0  # scenes whose first-ranked candidates (by the first fit) are added
    mining_top: int = 10  # candidates labelled per mining scene: the first fit's top ones
    classes: tuple[str, ...] = ()  # () = DEFAULT_CLASSES
    folds: int = 10
    seed: int = 0
    workers: int = 2
    classifiers: tuple[str, ...] = tuple(CLASSIFIERS)
    primitive: str = "held"  # one of classifier.PRIMITIVES: the grasps labelled

    def __post_init__(self) -> None:
        if self.primitive not in PRIMITIVES:
            raise ValueError(f"primitive must be one of {PRIMITIVES}, not {self.primitive!r}")
        if self.primitive == "pinch" and self.mining_scenes:
            raise ValueError("hard-example mining ranks held grasps; pinches are not mined")
        if self.scenes < 1 or self.grasps_per_scene < 1 or self.folds < 2 or self.workers < 1:
            raise ValueError("scenes, grasps_per_scene, workers must be >= 1 and folds >= 2")
        if self.mining_scenes < 0 or self.mining_top < 1:
            raise ValueError("mining_scenes must be >= 0 and mining_top >= 1")
        if self.perturbations < 0 or self.perturbations % 2:
            raise ValueError("perturbations must be an even number >= 0 (the vote needs no ties)")
        if not 0.0 <= self.clutter_fraction <= 1.0:
            raise ValueError("clutter_fraction must be in [0, 1]")
        unknown = set(self.classifiers) - set(CLASSIFIERS)
        if unknown or not self.classifiers:
            raise ValueError(f"classifiers must be among {sorted(CLASSIFIERS)}, got {unknown}")

    @property
    def object_classes(self) -> tuple[str, ...]:
        """The classes scenes are drawn from."""
        return tuple(self.classes or DEFAULT_CLASSES)


class ConstantScorer:
    """Scores every candidate 0.5: the planner's ranking then leaves them in candidate order."""

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return np.full(len(features), 0.5)


def features_of(grasps: Sequence[Grasp]) -> np.ndarray:
    """The grasps' features (G, len(FEATURE_NAMES)) in FEATURE_NAMES order."""
    return np.array([[g.features[n] for n in FEATURE_NAMES] for g in grasps]).reshape(
        -1, len(FEATURE_NAMES)
    )


def all_candidates(
    scene_input: SceneInput,
    settings: PlannerSettings,
    hand_only: bool = True,
    pinches: bool = False,
) -> GraspList:
    """Every candidate the planner's pipeline keeps on the scene, unscored (score 0.5); with
    pinches, its pinch candidates too."""
    planner = Planner(settings, scorer=ConstantScorer(), pinch_scorer=ConstantScorer())
    return planner.plan(
        scene_input, hand_only=hand_only, top_k=settings.max_candidates, pinches=pinches
    )


def training_planner_settings(seed: int) -> PlannerSettings:
    """The planner's defaults with more grasp points, orientations and pinch stations:
    more candidates to label per scene (thin objects flat on the table leave few that do not
    touch it), and pinches up to 12 cm from an object's balance point, so that the pinch
    classifier learns what the distance costs (object_features.balance_offset)."""
    base = PlannerSettings()
    return replace(
        base,
        seed=seed,
        max_candidates=3000,
        points=replace(base.points, count=100),
        orientations=replace(base.orientations, per_point=30),
        pinch=replace(base.pinch, stations=9, station_spacing=0.03),
    )


@dataclass(frozen=True)
class SceneLabels:
    """What one training scene gave: features (G, len(FEATURE_NAMES)), labels (G,), the lift
    outcome at each grasp's exact pose, timings."""

    seed: int
    kind: str
    features: np.ndarray
    labels: np.ndarray
    reasons: tuple[str, ...]
    candidates: int
    seconds: dict[str, float] = field(default_factory=dict)


def perturbed(palm: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The palm pose (4, 4) moved by a random execution error (PERTURB_SHIFT, PERTURB_TILT)."""
    moved = palm.copy()
    axis = rng.normal(size=3)
    tilt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * rng.normal(0.0, PERTURB_TILT))
    moved[:3, :3] = tilt.as_matrix() @ palm[:3, :3]
    moved[:3, 3] += rng.normal(0.0, PERTURB_SHIFT, 3)
    return moved


def candidates_to_label(
    cloud: SceneInput,
    seed: int,
    grasps: int,
    ranker: GraspClassifier | None,
    primitive: str = "held",
) -> tuple[int, list[Grasp]]:
    """How many candidates of the primitive the planner kept, and the ones to label: `grasps`
    drawn at random among all it keeps with the training settings (ranker None), or the `grasps`
    that `ranker` ranks first with the product's settings (hard examples: the ones selection
    meets)."""
    try:
        if ranker is None:
            pinches = primitive == "pinch"
            every = all_candidates(cloud, training_planner_settings(seed), pinches=pinches)
            found = [g for g in every.grasps if (g.descent > 0.0) == pinches]
            rng = np.random.default_rng(seed)
            return len(found), [found[i] for i in np.sort(rng.permutation(len(found))[:grasps])]
        planner = Planner(PlannerSettings(seed=seed), scorer=ranker)
        ranked = planner.plan(cloud, hand_only=True, top_k=grasps)
        return ranked.counts.get("collision_free", 0), ranked.grasps
    except (PlannerError, ValueError) as exc:  # a planner bug costs this scene, not the run
        log.warning("scene %d: the planner failed, no labels from it: %s", seed, exc)
        return 0, []


def label_scene(
    seed: int,
    clutter: bool,
    classes: Sequence[str],
    grasps: int,
    perturbations: int = 0,
    ranker: GraspClassifier | None = None,
    primitive: str = "held",
) -> SceneLabels:
    """Make, perceive and plan on one scene; lift-test up to `grasps` candidates
    (`candidates_to_label`), each at its pose and `perturbations` times near it; the label is the
    majority of the outcomes."""
    clock = {"start": time.perf_counter()}
    kind = "clutter" if clutter else "single"
    scene = make_scene(seed, clutter, classes)
    if scene is None:
        return SceneLabels(seed, kind, features_of([]), np.zeros(0, dtype=int), (), 0, {})
    (cloud,) = perceive(scene, seed)
    clock["perceived"] = time.perf_counter()
    found, chosen = candidates_to_label(cloud, seed, grasps, ranker, primitive)
    clock["planned"] = time.perf_counter()
    rng = np.random.default_rng(seed)
    tester = LiftTester(scene)
    results, labels = [], []
    for g in chosen:
        palm = palm_matrix(g)
        poses = [palm] + [perturbed(palm, rng) for _ in range(perturbations)]
        outcomes = [tester.trial(p, g.spread, g.preshape, g.descent) for p in poses]
        results.append(outcomes[0])
        labels.append(2 * sum(r.success for r in outcomes) > len(outcomes))
    clock["lifted"] = time.perf_counter()
    steps = list(clock.values())
    names = ("perceive", "plan", "lift")
    return SceneLabels(
        seed=seed,
        kind=kind,
        features=features_of(chosen),
        labels=np.array(labels, dtype=int),
        reasons=tuple(r.reason for r in results),
        candidates=found,
        seconds={n: b - a for n, a, b in zip(names, steps, steps[1:], strict=False)},
    )


def _label_job(
    job: tuple[int, bool, tuple[str, ...], int, int, GraspClassifier | None, str],
) -> SceneLabels:
    logging.basicConfig(level=logging.WARNING)
    return label_scene(*job)


def generate(
    settings: TrainingSettings, ranker: GraspClassifier | None = None
) -> tuple[LabelledSet, list[SceneLabels]]:
    """Label candidates on simulated scenes of the training classes: settings.scenes scenes and
    random candidates, or with a ranker, settings.mining_scenes others and its first-ranked."""
    count, base, grasps = (
        (settings.scenes, TRAIN_SEED_BASE, settings.grasps_per_scene)
        if ranker is None
        else (settings.mining_scenes, MINING_SEED_BASE, settings.mining_top)
    )
    n_clutter = round(count * settings.clutter_fraction)
    jobs = [
        (
            base + settings.seed * 1000 + k,
            k < n_clutter,
            settings.object_classes,
            grasps,
            settings.perturbations,
            ranker,
            settings.primitive,
        )
        for k in range(count)
    ]
    scenes = run_scenes(jobs, _label_job, settings.workers)
    return LabelledSet.concatenate([scene_set(s) for s in scenes]), scenes


def scene_set(labels: SceneLabels) -> LabelledSet:
    """One scene's labels as a LabelledSet (its rows grouped by the scene's seed)."""
    n = len(labels.labels)
    return LabelledSet(
        labels.features.reshape(-1, len(FEATURE_NAMES)),
        labels.labels.astype(int),
        np.full(n, labels.seed),
        np.array(labels.reasons, dtype=str).reshape(n),
    )


def mining_report(scenes: Sequence[SceneLabels]) -> dict[str, Any]:
    """What the first fit's own choices did on the mining scenes (new scenes, so held out): how
    often its first-ranked candidate held, and its top ones on average."""
    ranked = [s.labels for s in scenes if len(s.labels)]
    return {
        "scenes": len(scenes),
        "labelled": int(sum(len(r) for r in ranked)),
        "first_fit_top1_success": float(np.mean([r[0] for r in ranked])) if ranked else 0.0,
        "first_fit_top_success": float(np.mean(np.concatenate(ranked))) if ranked else 0.0,
    }


def train(
    settings: TrainingSettings, raw: LabelledSet | None = None
) -> tuple[GraspClassifier, dict[str, Any], LabelledSet]:
    """`stair-grasp train` but writing the file: the model, its report and the labelled set
    (generated unless given; with settings.mining_scenes, the mined examples added)."""
    t0 = time.perf_counter()
    if raw is None:
        raw, _ = generate(settings)
    t_data = time.perf_counter() - t0
    model, _ = learn(raw, settings.classifiers, settings.folds, settings.seed)
    mined: dict[str, Any] = {}
    if settings.mining_scenes:
        t_mine = time.perf_counter()
        hard, scenes = generate(settings, ranker=model)
        mined = {**mining_report(scenes), "seconds": time.perf_counter() - t_mine}
        log.info("mining: %s", mined)
        raw = LabelledSet.concatenate([raw, hard])
        model, _ = learn(raw, settings.classifiers, settings.folds, settings.seed)
    model.report.update(
        settings={**asdict(settings), "classes": list(settings.object_classes)},
        seconds={"data": t_data, "total": time.perf_counter() - t0},
        trained_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    )
    if mined:
        model.report["mining"] = mined
    return model, model.report, raw
