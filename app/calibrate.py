"""Calibration of a recorded session: the store's samples and commands as the model's
:class:`model.calibrate.Recording`, the fit, and its report. The CLI runs :func:`fit_session`
in its own process; the server runs :func:`fit_job` in a worker process (``app.jobs``).
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import secrets
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from app import stream
from app.hub import Hub
from app.jobs import Jobs, Slot, compile_first, with_eta
from app.link.messages import Imu
from app.profiles import Profile, ProfileError, Profiles
from app.session import compare as cmp
from app.session.store import Store
from model import DEG, FishParams, Gait
from model._typing import FloatArray
from model.calibrate import DEFAULT_PARAMS, FitError, FitResult, Recording, fit, max_model_runs
from model.params import BUILT_IN_VARIANTS
from model.replay import Schedule
from model.simulate import State
from model.stepper import Hold

if TYPE_CHECKING:
    from app.twin import Twin

log = logging.getLogger("fintwin.calibrate")
VARIANTS = BUILT_IN_VARIANTS  # the paper's model, then every extension
Progress = Callable[[dict[str, Any]], None]  # a job's progress (app.jobs), a fit's
Segment = tuple[float, float]  # a gait segment's start and end (robot time, s)
# the live refit's input (LiveCalibration.prepare): t_s, raw readings, command times and
# motions, gait segments, the prediction's initial state, the model's parameters
RefitInput = tuple[
    FloatArray, FloatArray, list[float], list[Gait | Hold], list[Segment], tuple[float, ...], dict[str, Any]
]


class FitProgress(Protocol):
    """:func:`fit_progress`'s reporter: a fit's progress (its ``info``) at a stage."""

    def __call__(self, info: dict[str, Any], stage: str = "fitting") -> None: ...


def recording(store: Store, session_id: int) -> Recording:
    """A session as the fit sees it. FitError for a session without IMU samples or gait.

    Its measured channels are the forward and lateral specific force levelled with the IMU's
    own attitude and the gyro's z (``app.session.compare.measured``: the model is planar; the
    store keeps the raw readings), as the live fidelity and the estimator compare them."""
    info = store.get(session_id)
    a = store.array(session_id, (*cmp.IMU_COLUMNS, "p_u", "p_v", "p_r"))
    if len(a) == 0:
        raise FitError(f"session {session_id} has no IMU samples: nothing to fit")
    t = a[:, 0]
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):  # the robot rebooted: keep the longest run of its clock
        edges = np.r_[0, back + 1, len(t)]
        i = int(np.argmax(np.diff(edges)))
        a = a[edges[i] : edges[i + 1]]
        t = a[:, 0]
    times: list[float] = []
    motions: list[Gait | Hold] = []
    for _, command, payload, t_eff in cmp.commands(store.events(session_id)):
        if command == "GAIT" and payload:
            motions.append(Gait.from_degrees(**payload))
        elif command == "POSE" and payload:
            motions.append(Hold(tuple(x * DEG for x in payload)))
        elif command == "STOP":
            motions.append(Hold.neutral())
        else:
            continue
        times.append(float(t_eff))
    order = np.argsort(times, kind="stable")
    times = [times[i] for i in order]
    motions = [motions[i] for i in order]
    if not any(isinstance(m, Gait) for m in motions):
        raise FitError(f"no gait ran in session {session_id} ({info['name']!r}): record one while a gait runs")
    end = float(t[-1]) + 1e-6
    ends = [*times[1:], end]
    segments = tuple(
        (max(ts, float(t[0])), te)
        for ts, te, m in zip(times, ends, motions, strict=True)
        if isinstance(m, Gait) and te > max(ts, t[0])
    )
    swimming = bool(times) and times[0] < t[0] and isinstance(motions[0], Gait)
    p0 = a[0, 7:10]  # the live predictor's surge, sway and yaw rate (the open-loop model's, not the estimator's)
    known = swimming and bool(np.all(np.isfinite(p0)))
    initial = State(*map(float, p0)) if known else State()
    return Recording(
        t_s=np.ascontiguousarray(t),
        **cmp.levelled(a[:, :7]),
        schedule=Schedule(tuple(times), tuple(motions)),
        segments=segments,
        initial=initial,
        initial_from="recording" if known else "rest",
    )


def start_params(
    store: Store, session_id: int, start: str | None, profiles: Profiles, rec: Recording | None = None
) -> tuple[FishParams, str]:
    """The model the fit starts from: a variant, a profile, or (None) the better of the two
    variants for this session (:func:`better_variant`; the model that predicted the session
    may be far off, and a fit from it can end in a valley of its own: issue 23)."""
    if start is None:
        name = better_variant(rec if rec is not None else recording(store, session_id))
        return FishParams.variant(name), name
    if start in VARIANTS:
        return FishParams.variant(start), start
    return profiles.get(start).params, start


def better_variant(rec: Recording) -> str:
    """``paper`` or ``extended``, whichever predicts the session better as it stands: the
    smaller sum over the channels of the residual's variance (its mean, a bias, taken off) in
    units of each channel's noise; ``extended`` when they tie or neither predicts."""
    from model.calibrate import noise
    from model.replay import predict

    ok = np.all(np.isfinite(rec.meas), axis=1)
    if ok.sum() < 20:
        return VARIANTS[-1]
    sigma = noise(rec.meas[ok])
    scores = []
    for pred in predict([FishParams.variant(v) for v in VARIANTS], rec.schedule, rec.t_s, rec.initial):
        e = (rec.as_measured(pred[:, :3])[ok] - rec.meas[ok]) / sigma
        scores.append(float(np.nansum(np.nanvar(e, axis=0))) if np.isfinite(e).any() else math.inf)
    return VARIANTS[0] if scores[0] < 0.99 * scores[1] else VARIANTS[1]


def parse_names(text: str | None) -> list[str]:
    if not text:
        return list(DEFAULT_PARAMS)
    return [n.strip() for n in text.split(",") if n.strip()]


def fit_session(
    data_dir: Path,
    session_id: int,
    names: list[str] | None = None,
    start: str | None = None,
    holdout: float = 0.3,
    save: str | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Fit a stored session; its report (``fintwin sessions fit --json``), with the fitted
    parameters as ``params``; ``save`` keeps them as a profile."""
    store = Store.open(data_dir)
    profiles = Profiles(data_dir)
    if save is not None:
        from app.profiles import check_name

        check_name(save)
        if save in profiles.names():
            raise ProfileError("name", f"a profile {save!r} exists: delete it first, or choose another name")
    names = names or list(DEFAULT_PARAMS)
    report_progress = fit_progress(progress, len(names))
    report_progress({"evaluations": 0}, "reading the session")
    rec = recording(store, session_id)
    params0, from_name = start_params(store, session_id, start, profiles, rec)
    report_progress({"evaluations": 0}, "the first model run (the first fit after an install compiles the model first)")
    # smooth: a session begun mid-swim starts the fit from the estimator's smoothed state at its
    # first sample (the live predictor's state only seeds the smoother)
    result = fit(rec, params0, names, holdout, progress=report_progress, smooth=True)
    report = report_of(result, session_id, from_name, holdout)
    info = store.get(session_id)
    if save is not None:
        profiles.save(
            Profile(
                save,
                result.params,
                time.time(),
                {
                    "session_id": session_id,
                    "session_name": info["name"],
                    "link_url": info["link_url"],
                    "from": from_name,
                },
                report,
            )
        )
        report["profile"] = save
    return report


FIT_EVALUATIONS = 60  # model.calibrate.fit's max_evaluations: least_squares' max_nfev


def fit_progress(progress: Progress | None, k: int, max_evaluations: int = FIT_EVALUATIONS) -> FitProgress:
    """The fit's progress as n of N: ``done`` model evaluations so far. The fit stops when it
    has converged, which it cannot know ahead, so ``of`` is None; ``at_most`` is the bound its
    budget sets (``model.calibrate.max_model_runs``: the fit, its reweighting, the seeded
    starts and the profile)."""
    at_most = max_model_runs(k, max_evaluations)

    def report(info: dict[str, Any], stage: str = "fitting") -> None:
        if progress is not None:
            n = int(info.get("evaluations", 0))
            progress(
                {
                    "done": n,
                    "of": None,
                    "at_most": at_most,
                    "unit": "model evaluations",
                    "stage": stage,
                    "evaluations": n,
                    "cost": info.get("cost"),
                }
            )  # evaluations: as the CLI's bar reads it

    return report


def report_of(result: FitResult, session_id: int, from_name: str, holdout: float) -> dict[str, Any]:
    out = result.report()
    out.update(
        {
            "session_id": session_id,
            "from": from_name,
            "holdout": holdout,
            "profile": None,
            "params": _params(result.params),
        }
    )
    return out


def _params(params: FishParams) -> dict[str, Any]:
    from model.params import to_dict

    out: dict[str, Any] = to_dict(params)
    return out


def fit_job(
    data_dir: str,
    session_id: int,
    names: list[str] | None,
    start: str | None,
    holdout: float,
    save: str | None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The server's fit, in a worker process: the fit's kernels compiled first (its time limit
    counts from there)."""
    compile_first(("fit",), progress, done=0, of=None, unit="model evaluations")
    return fit_session(Path(data_dir), session_id, names, start, holdout, save, progress)


def improvement(before: float | None, after: float | None) -> float | None:
    if before is None or after is None or before <= 0 or not math.isfinite(before):
        return None
    return 1.0 - after / before


# --- the server's side: fit jobs, and the live refit -----------------------------------------------
class Busy(Exception):
    """A fit of this session is running already."""


class FitJobs:
    """One fit at a time per session, in a worker process; each job's state on the stream."""

    def __init__(self, hub: Hub, jobs: Jobs, data_dir: Path) -> None:
        self.hub = hub
        self.jobs = jobs
        self.data_dir = Path(data_dir)
        self.latest: dict[int | None, stream.Fit] = {}  # session id -> its last job's message
        self.owners: dict[int, str | None] = {}  # session id -> who started its last job
        self._tasks: dict[int, asyncio.Task[None]] = {}

    def running(self, session_id: int) -> bool:
        task = self._tasks.get(session_id)
        return task is not None and not task.done()

    async def start(
        self,
        session_id: int,
        names: list[str],
        start: str | None,
        holdout: float,
        save: str | None,
        owner: str | None = None,
    ) -> stream.Fit:
        """Start a fit for ``owner``: Busy while one of this session runs, JobsBusy (app.jobs)
        when the owner holds its share of the workers or none is free."""
        if self.running(session_id):
            raise Busy(f"a fit of session {session_id} is running: wait for it, or cancel it (DELETE)")
        slot = await self.jobs.acquire(owner)
        if self.running(session_id):  # another request started one while this one waited
            slot.release()
            raise Busy(f"a fit of session {session_id} is running: wait for it, or cancel it (DELETE)")
        job_id = f"fit-{session_id}-{secrets.token_hex(3)}"
        first: list[dict[str, Any]] = []
        fit_progress(first.append, len(names))({"evaluations": 0}, "starting")
        msg = stream.Fit(
            job_id=job_id,
            session_id=session_id,
            state="running",
            started_wall=round(time.time(), 3),
            progress=with_eta(first[0], 0.0),
        )
        self._publish(msg)
        self.owners[session_id] = owner
        self._tasks[session_id] = asyncio.create_task(self._run(msg, names, start, holdout, save, slot), name=job_id)
        return msg

    async def _run(
        self, msg: stream.Fit, names: list[str], start: str | None, holdout: float, save: str | None, slot: Slot
    ) -> None:
        def progress(info: dict[str, Any]) -> None:
            self._publish(dataclasses.replace(msg, progress=info))

        try:
            report = await self.jobs.run(
                "app.calibrate:fit_job",
                str(self.data_dir),
                msg.session_id,
                names,
                start,
                holdout,
                save,
                timeout_s=600.0,
                on_progress=progress,
                slot=slot,
            )
        except asyncio.CancelledError:
            slot.release()
            self._publish(dataclasses.replace(msg, state="cancelled", error="cancelled"))
            raise
        except Exception as exc:  # the job's own error (FitError...), a timeout, no worker
            self._publish(dataclasses.replace(msg, state="failed", error=str(exc)))
            return
        self._publish(dataclasses.replace(msg, state="done", report=report))
        if report.get("profile"):
            self.hub.publish(
                stream.ProfilesEvent(source="live", wall_s=time.time(), action="saved", name=report["profile"])
            )

    def cancel(self, session_id: int) -> bool:
        task = self._tasks.get(session_id)
        if task is None or task.done():
            return False
        task.cancel()
        return True

    def _publish(self, msg: stream.Fit) -> None:
        self.latest[msg.session_id] = msg
        self.hub.publish(msg)

    def close(self) -> None:
        for task in self._tasks.values():
            task.cancel()


def fit_live(
    t_s: FloatArray,
    imu: FloatArray,
    times: list[float],
    motions: list[Gait | Hold],
    segments: list[Segment],
    initial: tuple[float, float, float],
    params: dict[str, Any],
    names: list[str],
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The live refit, in a worker process on one core: the last minute of the stream (``imu``:
    its raw readings, ax, ay, az, gx, gy, gz, levelled here as a recording is: the live
    predictor's levelling is aided by its own model's prediction, which the fit's models are not)."""
    try:
        import numba

        numba.set_num_threads(1)  # leave the other core to the server
    except (ImportError, ValueError):
        pass
    compile_first(("fit",), progress, done=0, of=None, unit="model evaluations")
    rec = Recording(
        t_s=t_s,
        **cmp.levelled(np.column_stack([t_s, imu])),
        schedule=Schedule(tuple(times), tuple(motions)),
        segments=tuple(segments),
        initial=State(*initial),
    )
    result = fit(
        rec, FishParams.from_dict(params), names, holdout=0.3, progress=progress, max_evaluations=30, profile=False
    )  # the Jacobian's intervals: the refit shares a core
    out = result.report()
    out["params"] = _params(result.params)
    return out


def suggestion_caveats(report: dict[str, Any], names: list[str]) -> list[str]:
    """What a suggestion must say before it is adopted: each value at (or within 1% of) a
    bound of the fit, a sensor bias beyond a plausible one, and a lack of fit (the values are
    then effective ones)."""
    out = []
    warnings = report.get("warnings") or []
    for n in names:
        if any(w.startswith(f"{n} = ") and "bound" in w for w in warnings):
            out.append(
                f"CAUTION: {n.split('.')[-1].replace('_', ' ')} is at a bound of the fit: no measurement, "
                "the model's form is what is off"
            )
    if any("plausibly" in w for w in warnings):
        out.append("CAUTION: a fitted sensor bias is larger than a sensor's can be: the model is off")
    if any(w.startswith("lack of fit") for w in warnings):
        out.append("the model cannot represent this robot: these are effective values")
    return out


class LiveCalibration:
    """While the robot swims, refit the last minute in the background (at most every
    ``every_s``), and offer the result when it would track the robot clearly better."""

    WINDOW_S = 60.0
    MIN_S = 20.0

    def __init__(
        self,
        twin: Twin,
        hub: Hub,
        jobs: Jobs,
        every_s: float = 10.0,
        names: list[str] | None = None,
        min_improvement: float = 0.1,
    ) -> None:
        self.twin = twin
        self.hub = hub
        self.jobs = jobs
        self.every_s = every_s
        self.names = names or list(DEFAULT_PARAMS)
        self.min_improvement = min_improvement
        # (t, ax, ay, az, gx, gy, gz, u, v, r): the raw readings (fit_live levels them) and the prediction's state
        self.samples: collections.deque[tuple[float, ...]] = collections.deque()
        self.commands: list[tuple[float, Gait | Hold]] = []
        self.suggestions: dict[str, tuple[stream.Suggestion, dict[str, Any]]] = {}
        self.fits = 0
        self._task: asyncio.Task[None] | None = None
        self._loop_task: asyncio.Task[None] | None = None
        twin.sample_sinks.append(self.on_sample)
        twin.command_sinks.append(self.on_command)

    def on_sample(self, imu: Imu, pred: stream.Pred | None) -> None:
        s = self.samples
        if s and imu.t_s < s[-1][0]:
            s.clear()  # a reboot: the clock went back
            self.commands.clear()
        if pred is None:
            return
        s.append((imu.t_s, imu.ax, imu.ay, imu.az, imu.gx, imu.gy, imu.gz, pred.u_m_s, pred.v_m_s, pred.r_rad_s))
        while s and s[0][0] < imu.t_s - self.WINDOW_S:
            s.popleft()

    def on_command(self, name: str, payload: Any, t_effective_s: float) -> None:
        if name == "GAIT" and payload:
            motion: Gait | Hold = Gait.from_degrees(**payload)
        elif name == "POSE" and payload:
            motion = Hold(tuple(x * DEG for x in payload))
        else:
            motion = Hold.neutral()
        self.commands.append((t_effective_s, motion))

    def start(self) -> None:
        self._loop_task = asyncio.create_task(self._loop(), name="live-calibration")

    def stop(self) -> None:
        for t in (self._loop_task, self._task):
            if t is not None:
                t.cancel()

    async def _loop(self) -> None:
        while True:
            await asyncio.sleep(self.every_s)
            if self._task is None or self._task.done():
                job = self.prepare()
                if job is not None:
                    self._task = asyncio.create_task(self._refit(*job))

    def prepare(self) -> RefitInput | None:
        """The refit's input, or None when the last minute has too little of a gait."""
        s = self.samples
        if len(s) < 50 or s[-1][0] - s[0][0] < self.MIN_S or not isinstance(self.twin.gait, Gait):
            return None
        a = np.array(s, dtype=np.float64)
        t0, t1 = a[0, 0], a[-1, 0]
        before = [c for c in self.commands if c[0] <= t0]
        cmds = before[-1:] + [c for c in self.commands if c[0] > t0]
        self.commands = cmds  # older ones are no use any more
        times, motions = [c[0] for c in cmds], [c[1] for c in cmds]
        segments = [
            (max(t, t0), times[i + 1] if i + 1 < len(times) else t1 + 1e-6)
            for i, (t, m) in enumerate(cmds)
            if isinstance(m, Gait)
        ]
        segments = [(a_, b_) for a_, b_ in segments if b_ > a_]
        if not segments:
            return None
        return (
            a[:, 0].copy(),
            a[:, 1:7].copy(),
            times,
            motions,
            segments,
            tuple(a[0, 7:10]),
            _params(self.twin.params),
        )

    async def _refit(
        self,
        t_s: FloatArray,
        meas: FloatArray,
        times: list[float],
        motions: list[Gait | Hold],
        segments: list[Segment],
        initial: tuple[float, ...],
        params: dict[str, Any],
    ) -> None:
        based_on = self.twin.profile or self.twin.params.variant_name
        try:
            report = await self.jobs.run(
                "app.calibrate:fit_live",
                t_s,
                meas,
                times,
                motions,
                segments,
                initial,
                params,
                self.names,
                timeout_s=120.0,
                owner="server",
            )
        except Exception as exc:  # a failed refit only means no suggestion this time
            log.info("the live refit did not finish: %s", exc)
            return
        self.fits += 1
        gain = improvement(report["before"]["holdout"]["accel_x"], report["after"]["holdout"]["accel_x"])
        if gain is None or gain < self.min_improvement:
            return
        fitted = {k: v for k, v in report["fitted"].items() if k in self.names and v["ci95"][0] is not None}
        if not fitted:
            return
        text = ", ".join(
            f"{k.split('.')[-1].replace('_', ' ')} {v['value']:.3g} +- {(v['ci95'][1] - v['ci95'][0]) / 2:.2g}"
            for k, v in fitted.items()
        )
        caveats = suggestion_caveats(report, list(fitted))
        sid = f"sug-{secrets.token_hex(4)}"
        msg = stream.Suggestion(
            suggestion_id=sid,
            text=f"{text} would cut the RMSE by {100 * gain:.0f}%" + "".join(f"; {c}" for c in caveats),
            values={k: v["value"] for k, v in fitted.items()},
            ci95={k: v["ci95"] for k, v in fitted.items()},
            improvement=round(gain, 4),
            window_s=round(float(t_s[-1] - t_s[0]), 2),
            based_on=based_on,
        )
        self.suggestions = {sid: (msg, report)}  # only the newest is on offer
        self.hub.publish(msg)

    def adopt(self, suggestion_id: str, name: str, profiles: Profiles) -> Profile:
        """Keep a suggestion as a profile (the caller switches the prediction to it)."""
        if suggestion_id not in self.suggestions:
            raise ProfileError(
                "suggestion_id",
                f"no suggestion {suggestion_id!r} is on offer (a newer one replaced it, or the server restarted)",
            )
        msg, report = self.suggestions[suggestion_id]
        prof = Profile(
            name,
            FishParams.from_dict(report["params"]),
            time.time(),
            {"live": True, "window_s": msg.window_s, "from": msg.based_on},
            {k: v for k, v in report.items() if k != "params"},
        )
        profiles.save(prof)
        return prof
