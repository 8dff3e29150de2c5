"""`stair-grasp eval --full-system`: grasps through the HTTP API of a running simulated system.

Where `stair-grasp eval` lift-tests the planner's grasps in-process, this drives every real
part: for each scene the simulator lays out novel-class objects (a single one, or clutter) from an
evaluation seed, then one POST /grasp runs sensors → perception → planner → OMPL → arm driver over
CAN → physics, and the job's record says how it ended. The scene loop is `stair-grasp demo`'s
(`api.demo.run_demo`); what is added here is the judging of the finished jobs.

Success is the executive's verdict (`succeeded`: fingers blocked on something and the cloud after
the lift no longer showing it on the table) confirmed by the simulator's ground truth: at the
job's last verify, some object stands at least CONFIRMED_RISE higher than when the job was
posted. A success the simulator does not confirm is a failure of its own ("unconfirmed"). A
failed job is put in one bucket, from its stage, reason and the motion planner's rejections (see
`failure_bucket`). Times come from the job record: POST to end is `updated - created`; POST to
first arm motion (when the job reached the move stage) is the time before the first stage (the
queue) plus the perceive and plan stages.
"""

from __future__ import annotations

import contextlib
import logging
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from stair_grasp.api.demo import DemoRun, run_demo
from stair_grasp.api.models import DEFAULT_ATTEMPTS, MAX_ATTEMPTS
from stair_grasp.common.bus import Bus, BusConfig, BusError
from stair_grasp.lab.evaluation import EVAL_SEED_BASE, PAPER, wilson
from stair_grasp.schemas import GroundTruthRequest, ObjectPoses, keys
from stair_grasp.simulator.objects import NOVEL_CLASSES, TRAIN_CLASSES

log = logging.getLogger(__name__)

KINDS = ("single", "clutter")
#: Failure buckets, in the order the report lists them.
BUCKETS = (
    "perception",  # no scene, an unusable cloud, or the lift could not be checked in the cloud
    "no candidate",  # the planner ranked no grasp
    "no IK",  # every candidate (or its pre-grasp / lift) lacks an arm IK solution
    "no path",  # some candidate had IK, none a collision-free motion (collisions or OMPL failed)
    "missed",  # the fingers closed on nothing, or lifted no weight
    "slipped",  # lost during the lift, or lifted without taking the object off the table
    "unconfirmed",  # the executive verified a lift the simulator did not see
    "arm",  # the arm driver refused or aborted a motion, or is not on the bus
    "other",
    "cancelled",
    "timeout",  # over --job-timeout: canceled by the evaluation
)
#: The executive's stages, in the order a job runs them.
STAGES = ("perceive", "plan", "move", "grasp", "lift", "verify", "place")
#: Targets of issue #7 (end-to-end success in simulation; planning = POST to first arm motion).
TARGETS = {"single": 0.85, "clutter": 0.80, "post_to_motion_median": 1.0}
#: m an object must have risen by the job's last verify for the simulator to confirm the lift
#: (the executive lifts 20 cm).
CONFIRMED_RISE = 0.05
TRUTH_TIMEOUT = 5.0  # s for the simulator's ground truth


@dataclass(frozen=True)
class FullSystemSettings:
    """Grasps per kind, the seed block (scene seeds start at EVAL_SEED_BASE + 1000 * seed), the
    classes (() = the simulator's novel classes), what follows a lift, the tries per job and the
    job timeout."""

    single: int = 10
    clutter: int = 5
    seed: int = 0
    classes: tuple[str, ...] = ()
    after: str = "hold"
    attempts: int = DEFAULT_ATTEMPTS
    job_timeout: float = 900.0

    def __post_init__(self) -> None:
        if self.single < 0 or self.clutter < 0:
            raise ValueError("grasp counts must be >= 0")
        if self.single + self.clutter == 0:
            raise ValueError("nothing to evaluate: no grasps")
        if self.seed < 0:
            raise ValueError("seed must be >= 0")
        if self.after not in ("place", "hold"):
            raise ValueError(f"after must be place or hold, got {self.after!r}")
        if not 1 <= self.attempts <= MAX_ATTEMPTS:
            raise ValueError(f"attempts must be 1 to {MAX_ATTEMPTS}, got {self.attempts}")
        if self.job_timeout <= 0:
            raise ValueError("the job timeout must be positive")
        trained = sorted(set(self.classes) & set(TRAIN_CLASSES))
        if trained:
            raise ValueError(f"evaluation classes must be novel, not training classes {trained}")
        unknown = sorted(set(self.classes) - set(NOVEL_CLASSES))
        if unknown:
            raise ValueError(f"unknown object classes {unknown}; novel ones: {NOVEL_CLASSES}")

    @property
    def chosen_classes(self) -> tuple[str, ...]:
        return self.classes or NOVEL_CLASSES

    def first_seed(self, kind: str) -> int:
        """The first scene seed of `kind`: single scenes first, then clutter, in one block."""
        base = EVAL_SEED_BASE + 1000 * self.seed
        return base if kind == "single" else base + self.single


@dataclass(frozen=True)
class Outcome:
    """One grasp as judged here; `bucket` is "" for a success."""

    kind: str
    seed: int
    objects: tuple[str, ...]
    job_id: str
    status: str
    stage: str
    reason: str
    bucket: str
    post_to_end: float
    post_to_motion: float | None
    timings: dict[str, float] = field(default_factory=dict)
    rejections: tuple[str, ...] = ()
    tries: int = 1  # the job's tries: the one it reports and those that missed before it
    rises: tuple[float, ...] = ()  # m the highest-risen object stood up at each verify, in turn
    pinches: tuple[bool, ...] = ()  # per try, in turn: its grasp was a pinch (none if unplanned)

    @property
    def rise(self) -> float | None:
        """The last verify's rise: the one that judges a success (None: no verify)."""
        return self.rises[-1] if self.rises else None


class GroundTruth:
    """Object heights from the simulator (sim/ground_truth) as each job goes: when it is posted
    and at each verify. `see` is the demo loop's on_progress; `rises(seed)` is how far the object
    that rose most had come up at each of that scene's verifies (none: no verify, or no answer)."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._posted: dict[int, dict[str, float]] = {}
        self._rises: dict[int, list[float]] = {}

    def see(self, seed: int, job: dict[str, Any]) -> None:
        if seed not in self._posted:
            self._posted[seed] = self._heights()
        elif job["status"] == "executing" and job["stage"] == "verify":
            now, then = self._heights(), self._posted[seed]
            rises = [z - then[name] for name, z in now.items() if name in then]
            if rises:
                self._rises.setdefault(seed, []).append(max(rises))

    def rises(self, seed: int) -> tuple[float, ...]:
        return tuple(self._rises.get(seed, ()))

    def _heights(self) -> dict[str, float]:
        try:
            truth = self._bus.request(
                keys.SIM_GROUND_TRUTH, GroundTruthRequest(), ObjectPoses, TRUTH_TIMEOUT
            )
        except BusError as exc:
            log.warning("no ground truth from the simulator: %s", exc)
            return {}
        return {o.name: float(o.pose.position[2]) for o in truth.objects}


def rejection_kind(rejection: str) -> str:
    """What the motion planner dropped a grasp for: "no IK", "collision" or "no path"."""
    text = rejection.lower()
    if "no ik" in text or "joint limits" in text or "its joints" in text:
        return "no IK"
    if "found no path" in text:
        return "no path"
    return "collision"


def failure_bucket(job: dict[str, Any], timed_out: bool = False) -> str:
    """The bucket (one of BUCKETS) a finished job's failure belongs to; "" if it succeeded."""
    status, stage, reason = job["status"], job["stage"] or "", job["reason"].lower()
    if status == "succeeded" and not timed_out:
        return ""
    if timed_out:
        return "timeout"
    if status == "canceled":
        return "cancelled"
    tries = job.get("attempts") or []
    if tries and stage in ("perceive", "plan"):  # a retry found nothing left to grasp: the
        last = tries[-1]  # object was pushed away or off the table by the miss before
        return failure_bucket(
            {"status": "aborted", "stage": last["stage"], "reason": last["reason"]}
        )
    if "on the bus" in reason:  # the guard: a service the job needs is gone
        return (
            "perception" if "perception" in reason else "arm" if "arm_driver" in reason else "other"
        )
    if "arm_driver" in reason or "arm driver" in reason:
        return "arm"
    if "perception" in reason or "no scene" in reason or "cannot verify" in reason:
        return "perception"
    if stage == "plan":
        return _plan_bucket(reason, job.get("rejections") or [])
    if (stage == "grasp" and "closed on nothing" in reason) or "feels no weight" in reason:
        return "missed"
    if "slipped" in reason or "still stands on the table" in reason:
        return "slipped"
    return "other"


#: The planner's words for a cloud no grasp can come from (scene_input's checks, pipeline).
_UNUSABLE_CLOUD = ("nothing above the table", "no grasp: the cloud", "none of the cloud",
                   "table_plane", "not in `base`")  # fmt: skip


def _plan_bucket(reason: str, rejections: Sequence[str]) -> str:
    if "found no grasp" in reason:
        if any(w in reason for w in _UNUSABLE_CLOUD):
            return "perception"
        if "no candidate has an arm ik" in reason:
            return "no IK"
        return "no candidate"
    if "no reachable grasp" in reason and rejections:
        kinds = {rejection_kind(r) for r in rejections}
        return "no IK" if kinds == {"no IK"} else "no path"
    return "other"


def post_to_motion(job: dict[str, Any]) -> float | None:
    """Seconds from POST to the first arm command (None: the job never reached the move stage):
    the time outside the stages (the queue, an upper bound) plus the first try's perceive and
    plan (the job's timings add up every try's)."""
    timings: dict[str, float] = job["timings"]
    if "move" not in timings:
        return None
    outside = max(0.0, float(job["updated"] - job["created"]) - sum(timings.values()))
    tries = job.get("attempts") or []
    first: dict[str, float] = tries[0]["timings"] if tries else timings
    return outside + first.get("perceive", 0.0) + first.get("plan", 0.0)


def outcome(run: DemoRun, kind: str, rises: Sequence[float]) -> Outcome:
    """A finished demo run judged; `rises` are the simulator's (GroundTruth.rises)."""
    job = run.job
    bucket = failure_bucket(job, run.timed_out)
    if not bucket and (not rises or rises[-1] < CONFIRMED_RISE):
        bucket = "unconfirmed"
    return Outcome(
        kind=kind,
        seed=run.seed,
        objects=tuple(run.objects),
        job_id=job["id"],
        status=job["status"],
        stage=job["stage"] or "",
        reason=job["reason"],
        bucket=bucket,
        post_to_end=job["updated"] - job["created"],
        post_to_motion=post_to_motion(job),
        timings=dict(job["timings"]),
        rejections=tuple(job.get("rejections") or ()),
        tries=1 + len(job.get("attempts") or ()),
        rises=tuple(rises),
        pinches=_pinches(job),
    )


def _pinches(job: dict[str, Any]) -> tuple[bool, ...]:
    """Whether each try's grasp was a pinch: the missed tries', then the last one's if it chose
    a grasp."""
    tries = [bool(a.get("pinch", False)) for a in job.get("attempts") or ()]
    if job.get("grasp"):
        tries.append(float(job["grasp"].get("descent", 0.0)) > 0.0)
    return tuple(tries)


def _times(values: Sequence[float | None]) -> dict[str, Any]:
    xs = [v for v in values if v is not None]
    if not xs:
        return {"n": 0, "median": None, "min": None, "max": None}
    return {"n": len(xs), "median": statistics.median(xs), "min": min(xs), "max": max(xs)}


def summarise(outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """Per kind: success with its Wilson 95 % interval beside the paper's and the target, times,
    failure buckets and the motion planner's rejections by kind."""
    out: dict[str, Any] = {}
    for kind in KINDS:
        rows = [o for o in outcomes if o.kind == kind]
        if not rows:
            continue
        ok = sum(not o.bucket for o in rows)
        first = sum(not o.bucket and o.tries == 1 for o in rows)
        lo, hi = wilson(ok, len(rows))
        buckets = {b: n for b in BUCKETS if (n := sum(o.bucket == b for o in rows))}
        rejections: dict[str, int] = {}
        for o in rows:
            for r in o.rejections:
                k = rejection_kind(r)
                rejections[k] = rejections.get(k, 0) + 1
        seen = {s for o in rows for s in o.timings}
        stages = [s for s in STAGES if s in seen] + sorted(seen - set(STAGES))
        out[kind] = {
            "grasps": len(rows),
            "successes": ok,
            "rate": ok / len(rows),
            "ci95": [lo, hi],
            "first_try": {"successes": first, "rate": first / len(rows)},
            "tries": sum(o.tries for o in rows),
            "paper": PAPER[kind],
            "target": TARGETS[kind],
            "post_to_end": _times([o.post_to_end for o in rows]),
            "post_to_motion": _times([o.post_to_motion for o in rows]),
            "stage_median": {
                s: statistics.median(o.timings[s] for o in rows if s in o.timings) for s in stages
            },
            "failures": buckets,
            "rejections": rejections,
        }
    return out


def run_full_system(
    settings: FullSystemSettings,
    bus_config: BusConfig,
    url: str,
    token: str,
    on_outcome: Callable[[Outcome], None] | None = None,
    truth: GroundTruth | None = None,
) -> dict[str, Any]:
    """Every grasp of `settings` against the running system; summary, settings, each grasp.
    `truth` defaults to the simulator's on the bus."""
    outcomes: list[Outcome] = []
    t0 = time.monotonic()
    with contextlib.ExitStack() as stack:
        if truth is None:
            truth = GroundTruth(stack.enter_context(Bus("eval-truth", bus_config)))
        for kind, n in zip(KINDS, (settings.single, settings.clutter), strict=True):
            if n == 0:
                continue

            def judged(run: DemoRun, kind: str = kind, truth: GroundTruth = truth) -> None:
                outcomes.append(outcome(run, kind, truth.rises(run.seed)))
                if on_outcome is not None:
                    on_outcome(outcomes[-1])

            run_demo(
                bus_config,
                url,
                token,
                scenes=n,
                seed=settings.first_seed(kind),
                kind=kind,
                after=settings.after,
                attempts=settings.attempts,
                job_timeout=settings.job_timeout,
                classes=settings.chosen_classes,
                on_run=judged,
                record_timeouts=True,
                on_progress=truth.see,
            )
    return {
        "summary": summarise(outcomes),
        "settings": {**asdict(settings), "classes": list(settings.chosen_classes)},
        "seconds": time.monotonic() - t0,
        "grasps": [asdict(o) for o in outcomes],
    }


def format_outcome(o: Outcome) -> str:
    """One grasp as a line (also the progress line while the evaluation runs)."""
    motion = "-" if o.post_to_motion is None else f"{o.post_to_motion:.1f}"
    reason = o.reason if o.bucket else ""
    if o.bucket == "unconfirmed":
        up = "none" if o.rise is None else f"{o.rise * 100:.1f} cm"
        reason = f"the executive verified a lift the simulator did not see (highest rise: {up})"
    objects = (
        ", ".join(o.objects) if len(o.objects) < 2 else f"{len(o.objects)}: {', '.join(o.objects)}"
    )
    return (
        f"{o.kind:<8} {o.seed:>6}  {objects[:28]:<28} {o.status:<10} {o.tries:>5} "
        f"{o.stage or '-':<8} {o.bucket or 'ok':<12} {o.post_to_end:7.1f} {motion:>7}  {reason}"
    )


def format_report(result: dict[str, Any]) -> str:
    """The summary, failure buckets and every grasp as tables a person reads."""
    summary = result["summary"]
    lines = [
        f"full system through HTTP: {sum(r['grasps'] for r in summary.values())} grasps, "
        f"classes {', '.join(result['settings']['classes'])}, after {result['settings']['after']}, "
        f"up to {result['settings']['attempts']} tries each, {result['seconds'] / 60:.1f} min",
        f"{'kind':<8} {'grasps':>6}  {'success (95% CI)':<24} {'first try':>9} {'tries':>5} "
        f"{'target':>6}  paper",
    ]
    for kind, row in summary.items():
        lo, hi = row["ci95"]
        cell = f"{row['rate']:.1%} [{lo:.1%}, {hi:.1%}]"
        paper = ", ".join(f"{k} {v:.0%}" for k, v in row["paper"].items())
        lines.append(
            f"{kind:<8} {row['grasps']:>6}  {cell:<24} {row['first_try']['rate']:>9.0%} "
            f"{row['tries']:>5} {row['target']:>6.0%}  {paper}"
        )
    lines.append(
        f"seconds  {'POST→end median':>16} {'max':>7}   {'POST→first motion median':>24} {'max':>6}"
        f"   (target median ≤ {TARGETS['post_to_motion_median']:.0f} s)"
    )
    for kind, row in summary.items():
        end, motion = row["post_to_end"], row["post_to_motion"]
        lines.append(
            f"{kind:<8} {_s(end['median']):>16} {_s(end['max']):>7}   "
            f"{_s(motion['median']):>24} {_s(motion['max']):>6}   (n={motion['n']})"
        )
    for kind, row in summary.items():
        stages = ", ".join(f"{s} {v:.1f}" for s, v in row["stage_median"].items())
        lines.append(f"{kind} stage medians (s): {stages}")
    lines.append(f"{'failures':<13} " + " ".join(f"{k:>8}" for k in summary))
    for bucket in BUCKETS:
        counts = [row["failures"].get(bucket, 0) for row in summary.values()]
        if any(counts):
            lines.append(f"{bucket:<13} " + " ".join(f"{n:>8}" for n in counts))
    for kind, row in summary.items():
        if row["rejections"]:
            dropped = ", ".join(f"{k} {n}" for k, n in sorted(row["rejections"].items()))
            lines.append(f"{kind} grasps the motion planner dropped: {dropped}")
    lines.append(
        f"{'kind':<8} {'seed':>6}  {'objects':<28} {'status':<10} {'tries':>5} {'stage':<8} "
        f"{'bucket':<12} "
        f"{'end s':>7} {'motion':>7}  reason"
    )
    lines += [format_outcome(Outcome(**g)) for g in result["grasps"]]
    return "\n".join(lines)


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"
