"""Work shared out: jobs, their leases, "looked, fine" marks, agreement between two copies, and progress.

A job is an ordered list of frames (a frame range, a sequence, or the top suspects of the triage), cut by a
reviewer. Each of its ``copies`` is a slot that one person holds on a lease; the lease runs from the
holder's last activity (taking the job, marking a frame, flagging one of its frames, renewing). A holder
quiet for longer than ``lease_s`` has lost it: the slot is in the pool, for anyone to take. Nothing has to
run for that to happen: who holds a slot is read against the clock.

A frame is looked at in a slot when it is marked "fine" or a flag of the holder covers it; a flagged mark
counts only while its flag is not withdrawn and still covers the frame, so undo and edits need no bookkeeping.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Iterable
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import and_, bindparam, func, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import Connection
from sqlalchemy.orm import Session

from .core import Actor, Conflict, Forbidden, Invalid, NotFound, StoreCore
from .models import Annotator, AuditEntry, Base, Flag, Job, JobFrame, JobMark, JobSlot, TriageFrame, plain, utcnow
from .records import (
    Agreement,
    Disagreement,
    JobFramePage,
    JobFrameRecord,
    JobRecord,
    JobSlotRecord,
    ReasonAgreement,
)

MAX_JOB_FRAMES = 50_000  # a job is a day's work or less; a longer one is cut in several
MAX_COPIES = 3
DEFAULT_LEASE_S = 1800
MARKS, JOB_FRAMES = Base.metadata.tables["job_marks"], Base.metadata.tables["job_frames"]
SLOTS = Base.metadata.tables["job_slots"]
SESSION_GAP_S = 600  # frames/hour counts working time: a pause longer than this ends a session


def _utc(t: datetime) -> datetime:
    """In UTC: SQLite hands datetimes back naive (they were written in UTC), PostgreSQL in its time zone."""
    return t.astimezone(UTC) if t.tzinfo else t.replace(tzinfo=UTC)


def _aware(t: datetime | None) -> datetime | None:
    return None if t is None else _utc(t)


def _live(slot: Any, lease_s: int, now: datetime) -> bool:
    """Whether ``slot`` (a JobSlot, or a row with its ``annotator_id`` and ``active_at``) is held now."""
    active = _aware(slot.active_at)
    return slot.annotator_id is not None and active is not None and active + timedelta(seconds=lease_s) > now


def _live_marks(slot_ids: list[int]) -> Any:
    """The marks that count, of these slots: "fine" ones, and flagged ones whose flag is not withdrawn and
    still covers the frame."""
    return _live_marks_where(JobMark.slot_id.in_(slot_ids))


def _live_marks_where(*conditions: Any) -> Any:
    m = JobMark
    return (
        select(m.slot_id, m.annotator_id, m.sequence, m.frame, m.verdict, Flag.reason_code, m.at)
        .outerjoin(Flag, Flag.id == m.flag_id)
        .where(
            *conditions,
            or_(
                m.flag_id == "",
                and_(Flag.status != "withdrawn", Flag.sequence == m.sequence, Flag.frame_start <= m.frame,
                     Flag.frame_end >= m.frame),
            ),
        )
    )  # fmt: skip


# The statements of the per-frame routes, built once (building a statement costs more than running it).
_MY_SLOTS = (
    select(Job.frame_count, Job.lease_s, JobSlot.id, JobSlot.seat, JobSlot.annotator_id, JobSlot.active_at)
    .outerjoin(JobSlot, and_(JobSlot.job_id == Job.id, JobSlot.annotator_id == bindparam("who")))
    .where(Job.id == bindparam("job"))
    .order_by(JobSlot.seat)
)
_JOB_FRAME_AT = (
    select(JobFrame.position, JobFrame.sequence, JobFrame.frame, JobFrame.stamp)
    .where(JobFrame.job_id == bindparam("job"), JobFrame.sequence == bindparam("sequence"),
           JobFrame.frame == bindparam("frame"))
    .order_by(JobFrame.position)
    .limit(1)
)  # fmt: skip
_JOB_FRAMES_PAGE = (
    select(JobFrame.position, JobFrame.sequence, JobFrame.frame, JobFrame.stamp)
    .where(JobFrame.job_id == bindparam("job"))
    .order_by(JobFrame.position)
    .offset(bindparam("offset"))
    .limit(bindparam("limit"))
)
_HELD_BY = (
    select(JobSlot.id, JobSlot.job_id, JobSlot.annotator_id, JobSlot.active_at, Job.lease_s)
    .join(Job, Job.id == JobSlot.job_id)
    .where(JobSlot.annotator_id == bindparam("who"))
)
_JOB_FRAMES_IN = select(JobFrame.frame).where(
    JobFrame.job_id == bindparam("job"), JobFrame.sequence == bindparam("sequence"),
    JobFrame.frame >= bindparam("start"), JobFrame.frame <= bindparam("end")
)  # fmt: skip
_LIVE_OF_SLOT_ROWS = _live_marks_where(JobMark.slot_id == bindparam("slot"))
_LIVE_OF_SLOT = _LIVE_OF_SLOT_ROWS.subquery()
_SEEN = select(func.count()).select_from(select(_LIVE_OF_SLOT.c.sequence, _LIVE_OF_SLOT.c.frame).distinct().subquery())
_SAID_OF_FRAME = _live_marks_where(
    JobMark.slot_id == bindparam("slot"), JobMark.sequence == bindparam("sequence"), JobMark.frame == bindparam("frame")
)
_RENEW = update(SLOTS).where(SLOTS.c.id == bindparam("slot")).values(active_at=bindparam("now"))


def _frame_record(row: Any, said: set[str] | None) -> JobFrameRecord:
    """A job frame's row with what a copy says of it (None: not looked at; an empty set: fine)."""
    verdict = None if said is None else ("flagged" if said else "fine")
    return JobFrameRecord(position=row.position, sequence=row.sequence, frame=row.frame, stamp=row.stamp,
                          verdict=verdict, reasons=sorted(said or ()))  # fmt: skip


def _verdicts(rows: Iterable[Any]) -> dict[int, dict[tuple[str, int], set[str]]]:
    """Per slot, per frame looked at, the reasons flagged (empty: fine)."""
    out: dict[int, dict[tuple[str, int], set[str]]] = defaultdict(dict)
    for slot_id, _, seq, frame, verdict, reason, _ in rows:
        reasons = out[slot_id].setdefault((seq, frame), set())
        if verdict == "flagged" and reason:
            reasons.add(reason)
    return out


def kappa(a: list[bool], b: list[bool]) -> float | None:
    """Cohen's κ of two raters' yes/no labels of the same items; None when it is undefined (no items, or
    both said the same one thing of every item: chance explains all)."""
    n = len(a)
    if n == 0:
        return None
    po = sum(x == y for x, y in zip(a, b, strict=True)) / n
    pa, pb = sum(a) / n, sum(b) / n
    pe = pa * pb + (1 - pa) * (1 - pb)
    if pe >= 1:
        return None
    return (po - pe) / (1 - pe)


class JobsPart(StoreCore):
    # ------------------------------------------------------------------------------------------ jobs
    def create_job(
        self,
        actor: Actor,
        *,
        name: str,
        kind: str,
        spec: dict[str, Any],
        frames: list[tuple[str, int, str]],
        assignees: list[str] = (),  # type: ignore[assignment]
        copies: int = 1,
        lease_s: int = DEFAULT_LEASE_S,
    ) -> JobRecord:
        """A job over ``frames`` (sequence, frame, stamp; in the order to work them), in ``copies`` copies;
        the first ones leased to ``assignees`` (names) from now. Reviewers and admins cut jobs."""
        if not actor.can("reviewer"):
            raise Forbidden(f"cutting jobs needs the reviewer role; {actor.name} is {actor.role}")
        if not frames:
            raise Invalid("the job has no frames: nothing matches what was asked")
        if len(frames) > MAX_JOB_FRAMES:
            raise Invalid(f"{len(frames)} frames is more than a job takes ({MAX_JOB_FRAMES}): cut it in several")
        if len(set(assignees)) != len(assignees):
            raise Invalid("an assignee is named twice: the copies of a job go to different people")
        copies = max(copies, len(assignees))
        if not 1 <= copies <= MAX_COPIES:
            raise Invalid(f"a job has 1–{MAX_COPIES} copies, not {copies}")
        if not 1 <= lease_s <= 7 * 86400:
            raise Invalid(f"a lease is 1 s to 7 days, not {lease_s} s")
        now = utcnow()
        with self._tx(write=True) as s:
            people = {a.name: a for a in s.scalars(select(Annotator).where(Annotator.name.in_(list(assignees))))}
            for who in assignees:
                if who not in people:
                    raise Invalid(f"no annotator {who!r} (wildcross-viewer annotators list shows who there is)")
                if not people[who].active:
                    raise Invalid(f"{who}'s token is revoked: reissue it first (annotators reissue {who})")
            name = name.replace("\x00", "").strip()[:200] or f"{kind} job"  # PostgreSQL text takes no NUL
            job = Job(name=name, kind=kind, spec=spec, copies=copies, lease_s=lease_s, frame_count=len(frames),
                      created_by=actor.id, created_at=now)  # fmt: skip
            s.add(job)
            s.flush()
            rows = [{"job_id": job.id, "position": k, "sequence": seq, "frame": i, "stamp": stamp}
                    for k, (seq, i, stamp) in enumerate(frames)]  # fmt: skip
            for k in range(0, len(rows), 1000):
                s.connection().execute(JOB_FRAMES.insert(), rows[k : k + 1000])
            for seat in range(1, copies + 1):
                holder = people[assignees[seat - 1]] if seat <= len(assignees) else None
                s.add(JobSlot(job_id=job.id, seat=seat, annotator_id=holder.id if holder else None,
                              active_at=now if holder else None))  # fmt: skip
            s.add(AuditEntry(actor_id=actor.id, action="create_job", entity="job", entity_id=str(job.id),
                             after={"name": job.name, "kind": kind, "spec": spec, "frames": len(frames),
                                    "copies": copies, "lease_s": lease_s, "assignees": list(assignees)}))  # fmt: skip
            s.flush()
            return self._job_records(s, [job], now)[0]

    def jobs(self, *, holder: int | None = None, open_only: bool = False, limit: int = 200) -> list[JobRecord]:
        """Jobs, newest first: those ``holder`` holds a live lease on, or (``open_only``) those with a copy in
        the pool; all of them otherwise."""
        now = utcnow()
        with self._tx() as s:
            q = select(Job).order_by(Job.id.desc())
            if holder is not None or open_only:
                slots = s.execute(select(JobSlot, Job.lease_s).join(Job, Job.id == JobSlot.job_id)).all()
                wanted = {
                    slot.job_id
                    for slot, lease in slots
                    if (holder is not None and slot.annotator_id == holder and _live(slot, lease, now))
                    or (open_only and not _live(slot, lease, now))
                }
                q = q.where(Job.id.in_(wanted))
            return self._job_records(s, list(s.scalars(q.limit(limit))), now)

    def job(self, job_id: int) -> JobRecord:
        with self._tx() as s:
            job = s.get(Job, job_id)
            if job is None:
                raise NotFound(f"no job {job_id}")
            return self._job_records(s, [job], utcnow())[0]

    def _job_records(self, s: Session, jobs: list[Job], now: datetime) -> list[JobRecord]:
        ids = [j.id for j in jobs]
        if not ids:
            return []
        slots = list(s.scalars(select(JobSlot).where(JobSlot.job_id.in_(ids)).order_by(JobSlot.job_id, JobSlot.seat)))
        names = dict(s.execute(select(Annotator.id, Annotator.name)).all())
        seen: dict[int, int] = defaultdict(int)
        for slot_id, frames in _verdicts(s.execute(_live_marks([x.id for x in slots]))).items():
            seen[slot_id] = len(frames)
        lease = {j.id: j.lease_s for j in jobs}
        by_job: dict[int, list[JobSlotRecord]] = defaultdict(list)
        for slot in slots:
            live = _live(slot, lease[slot.job_id], now)
            active = _aware(slot.active_at)
            by_job[slot.job_id].append(
                JobSlotRecord(
                    seat=slot.seat,
                    holder=names.get(slot.annotator_id) if live and slot.annotator_id else None,
                    holder_id=slot.annotator_id if live else None,
                    active_at=plain(active) if active else None,
                    expires_at=plain(active + timedelta(seconds=lease[slot.job_id])) if live and active else None,
                    seen=seen[slot.id],
                )
            )
        return [
            JobRecord(id=j.id, name=j.name, kind=j.kind, spec=j.spec, copies=j.copies, lease_s=j.lease_s,
                      frames=j.frame_count, created_by=j.created_by, created_at=plain(j.created_at),
                      slots=by_job[j.id])
            for j in jobs
        ]  # fmt: skip

    def _held(self, s: Session, actor: Actor, job_id: int, now: datetime) -> tuple[Job, JobSlot | None]:
        job = s.get(Job, job_id)
        if job is None:
            raise NotFound(f"no job {job_id}")
        for slot in s.scalars(select(JobSlot).where(JobSlot.job_id == job_id, JobSlot.annotator_id == actor.id)):
            if _live(slot, job.lease_s, now):
                return job, slot
        return job, None

    def take_job(self, actor: Actor, job_id: int) -> JobRecord:
        """Take a copy of the job from the pool (a lease from now), or renew the lease on the one you hold.
        Conflict when every copy is held by someone else."""
        if not actor.can("annotator"):
            raise Forbidden(f"working jobs needs the annotator role; {actor.name} is {actor.role}")
        now = utcnow()
        with self._tx(write=True) as s:
            job, mine = self._held(s, actor, job_id, now)
            if mine is None:
                free = [x for x in s.scalars(select(JobSlot).where(JobSlot.job_id == job_id).order_by(JobSlot.seat))
                        if not _live(x, job.lease_s, now)]  # fmt: skip
                if not free:
                    raise Conflict(f"every copy of job {job_id} is held by someone else: take another job")
                mine = free[0]
                before = {"seat": mine.seat, "holder": mine.annotator_id, "active_at": plain(mine.active_at)}
                mine.annotator_id = actor.id
                s.add(AuditEntry(actor_id=actor.id, action="take_job", entity="job", entity_id=str(job_id),
                                 before=before, after={"seat": mine.seat, "holder": actor.id}))  # fmt: skip
            mine.active_at = now
            s.flush()
            return self._job_records(s, [job], now)[0]

    def leave_job(self, actor: Actor, job_id: int) -> JobRecord:
        """Give your copy of the job back to the pool (its marks stay)."""
        now = utcnow()
        with self._tx(write=True) as s:
            job, mine = self._held(s, actor, job_id, now)
            if mine is None:
                raise Conflict(f"you hold no copy of job {job_id} (your lease may have run out)")
            mine.annotator_id, mine.active_at = None, None
            s.add(AuditEntry(actor_id=actor.id, action="leave_job", entity="job", entity_id=str(job_id),
                             after={"seat": mine.seat}))  # fmt: skip
            s.flush()
            return self._job_records(s, [job], now)[0]

    def _my_slot(
        self, s: Session | Connection, actor: Actor | None, job_id: int, now: datetime
    ) -> tuple[int, Any | None]:
        """The job's frame count and the live slot ``actor`` holds in it (id, seat), if any; NotFound when
        there is no such job. One query: this is asked on every frame a person works."""
        rows = s.execute(_MY_SLOTS, {"job": job_id, "who": actor.id if actor is not None else None}).all()
        if not rows:
            raise NotFound(f"no job {job_id}")
        mine = next((r for r in rows if r.id is not None and _live(r, r.lease_s, now)), None)
        return rows[0].frame_count, mine

    def job_frames(self, actor: Actor | None, job_id: int, *, offset: int = 0, limit: int = 1000) -> JobFramePage:
        """The job's frames in order, with what the copy ``actor`` holds says of each."""
        now = utcnow()
        with self._read_connection() as s:  # every page a person opens asks it: no transaction of its own
            total, mine = self._my_slot(s, actor, job_id, now)
            verdicts = _verdicts(s.execute(_LIVE_OF_SLOT_ROWS, {"slot": mine.id})).get(mine.id, {}) if mine else {}
            rows = s.execute(_JOB_FRAMES_PAGE, {"job": job_id, "offset": offset, "limit": limit})
            frames = [_frame_record(r, verdicts.get((r.sequence, r.frame))) for r in rows]
            return JobFramePage(job=job_id, seat=mine.seat if mine else None, total=total, seen=len(verdicts),
                                offset=offset, frames=frames)  # fmt: skip

    def mark_job_frame(self, actor: Actor, job_id: int, sequence: str, frame: int) -> JobFramePage:
        """ "Looked, fine": the frame is seen in your copy of the job; the lease is renewed. Conflict when you
        hold no live copy (the lease ran out: take the job again). Answers what :meth:`job_frames` says of
        that frame now."""
        now = utcnow()
        # SQLite takes one writer at a time: what need not be in the writing transaction is read around it (a
        # job's frames never change; the answer is read after the commit, as the job's frame list would be).
        with self._read_connection() as conn:
            row = conn.execute(_JOB_FRAME_AT, {"job": job_id, "sequence": sequence, "frame": frame}).first()
        with self._tx(write=True) as s:
            total, mine = self._my_slot(s, actor, job_id, now)
            if mine is None:
                raise Conflict(f"you hold no copy of job {job_id}: your lease ran out or it was never yours; "
                               "take it again from the pool")  # fmt: skip
            if row is None:
                raise Invalid(f"{sequence} frame {frame} is not one of job {job_id}'s frames")
            self._insert_marks(s, [{"slot_id": mine.id, "sequence": sequence, "frame": frame,
                                    "annotator_id": actor.id, "verdict": "fine", "flag_id": "",
                                    "at": now}])  # fmt: skip
            s.execute(_RENEW, {"slot": mine.id, "now": now})
        with self._read_connection() as conn:  # this frame's marks and a count, not every verdict of the copy
            seen = conn.scalar(_SEEN, {"slot": mine.id})
            said = _verdicts(conn.execute(_SAID_OF_FRAME, {"slot": mine.id, "sequence": sequence, "frame": frame}))
        record = _frame_record(row, said.get(mine.id, {}).get((sequence, frame)))
        return JobFramePage(job=job_id, seat=mine.seat, total=total, seen=int(seen or 0), offset=row.position,
                            frames=[record])  # fmt: skip

    def _insert_marks(self, s: Session, rows: list[dict[str, Any]]) -> None:
        """Add marks; one already there (the same slot, frame and flag) stays as it was."""
        if not rows:
            return
        stmt = (sqlite.insert if self.is_sqlite else postgresql.insert)(MARKS).on_conflict_do_nothing(
            index_elements=["slot_id", "sequence", "frame", "flag_id"]
        )
        s.connection().execute(stmt, rows)

    def _mark_job_frames(self, s: Session, actor: Actor, flag_id: str, sequence: str, start: int, end: int) -> None:
        """A new flag on frames of a job its maker holds: those frames are seen (flagged) in that copy, and
        the lease is renewed. In the flag's own transaction."""
        now = utcnow()
        for slot in s.execute(_HELD_BY, {"who": actor.id}):
            if not _live(slot, slot.lease_s, now):
                continue
            frames = s.scalars(_JOB_FRAMES_IN, {"job": slot.job_id, "sequence": sequence, "start": start, "end": end})
            rows = [{"slot_id": slot.id, "sequence": sequence, "frame": f, "annotator_id": actor.id,
                     "verdict": "flagged", "flag_id": flag_id, "at": now} for f in frames]  # fmt: skip
            if rows:
                self._insert_marks(s, rows)
                s.execute(_RENEW, {"slot": slot.id, "now": now})

    # ------------------------------------------------------------------------------------- agreement
    def agreement(self, *, job_id: int | None = None, limit: int = 200) -> Agreement:
        """Over the jobs with two (or more) copies each looked at by a different person: per frame both
        looked at, whether they said the same (the same reasons, or both fine); Cohen's κ per reason (was the
        frame flagged with it or not); the frames they disagree on (the first ``limit``), for a reviewer."""
        return self._agreement(job_id, limit)[0]

    def _agreement(self, job_id: int | None, limit: int) -> tuple[Agreement, dict[str, dict[str, float]]]:
        """The agreement, and per annotator the frames compared and the share agreed."""
        with self._tx() as s:
            q = select(JobSlot).join(Job, Job.id == JobSlot.job_id).where(Job.copies >= 2)
            if job_id is not None:
                if s.get(Job, job_id) is None:
                    raise NotFound(f"no job {job_id}")
                q = q.where(JobSlot.job_id == job_id)
            slots = list(s.scalars(q))
            rows = list(s.execute(_live_marks([x.id for x in slots]))) if slots else []
            names = dict(s.execute(select(Annotator.id, Annotator.name)).all())
            stamps: dict[tuple[int, str, int], str] = {}
            if rows:
                jobs_q = select(JobFrame.job_id, JobFrame.sequence, JobFrame.frame, JobFrame.stamp).where(
                    JobFrame.job_id.in_({x.job_id for x in slots})
                )
                stamps = {(j, seq, f): st for j, seq, f, st in s.execute(jobs_q)}
        return _agree(slots, rows, names, stamps, limit)

    # -------------------------------------------------------------------------------------- progress
    def progress(self, dataset: str, frames: dict[str, int]) -> dict[str, Any]:
        """The numbers of /progress: per sequence (of ``frames``, its frame counts) the frames seen, flagged,
        confirmed and fixed; per annotator frames looked at, frames/hour and agreement; flags per reason by
        day (or hour)."""
        with self._tx() as s:
            flags = s.execute(select(Flag.sequence, Flag.frame_start, Flag.frame_end, Flag.status, Flag.reason_code,
                                     Flag.created_at, Flag.created_by)).all()  # fmt: skip
            marks = s.execute(_live_marks(list(s.scalars(select(JobSlot.id))))).all()
            fine = s.execute(select(TriageFrame.sequence, TriageFrame.frame, TriageFrame.fine_by, TriageFrame.fine_at)
                             .where(TriageFrame.dataset == dataset,
                                    TriageFrame.fine_at.is_not(None))).all()  # fmt: skip
            names = dict(s.execute(select(Annotator.id, Annotator.name)).all())
        agreement, agree = self._agreement(None, 0)

        covered: dict[str, dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
        for seq, a, b, status, *_ in flags:
            if status == "withdrawn":
                continue
            top = min(b, frames.get(seq, b + 1) - 1)
            span = range(a, top + 1)
            covered[seq]["flagged"].update(span)
            if status in ("confirmed", "fixed"):
                covered[seq][status].update(span)
        seen: dict[str, set[int]] = defaultdict(set)
        for _, _, seq, frame, *_ in marks:
            seen[seq].add(frame)
        for seq, frame, _, _ in fine:
            if frame is not None:
                seen[seq].add(frame)
        sequences = []
        for seq in sorted(set(frames) | set(covered) | set(seen)):
            total = frames.get(seq, 0)
            got = {k: len(covered[seq][k]) for k in ("flagged", "confirmed", "fixed")}
            got["seen"] = len(seen[seq] | covered[seq]["flagged"])
            sequences.append({"sequence": seq, "frames": total, **got,
                              **{f"{k}_share": (got[k] / total if total else None) for k in got}})  # fmt: skip

        # per annotator: frames looked at (job marks, "looks fine" in the triage, frames they flagged)
        times: dict[int, list[datetime]] = defaultdict(list)
        looked: dict[int, set[tuple[str, int]]] = defaultdict(set)
        for _, who, seq, frame, _, _, at in marks:
            looked[who].add((seq, frame))
            times[who].append(_utc(at))
        for seq, frame, who, at in fine:
            if frame is not None and who is not None and at is not None:
                looked[who].add((seq, frame))
                times[who].append(_utc(at))
        for seq, a, b, _, _, at, who in flags:
            looked[who].update((seq, f) for f in range(a, min(b, a + 10_000) + 1))
            times[who].append(_utc(at))
        annotators = []
        for who in sorted(looked, key=lambda w: names.get(w, "")):
            hours = _working_hours(times[who])
            name = names.get(who, f"#{who}")
            annotators.append({"annotator": name, "frames": len(looked[who]), "hours": hours,
                               "frames_per_hour": len(looked[who]) / hours if hours else None,
                               "agreement": agree.get(name, {}).get("share"),
                               "compared": agree.get(name, {}).get("frames", 0)})  # fmt: skip

        stamps = [_utc(f[5]) for f in flags]
        hourly = bool(stamps) and (max(stamps) - min(stamps)) < timedelta(days=3)
        per: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        for _, _, _, _, reason, at, _ in flags:
            bucket = _utc(at).strftime("%Y-%m-%dT%H:00Z" if hourly else "%Y-%m-%d")
            per[bucket][reason] += 1
        buckets = sorted(per)
        reasons = sorted({r for b in per.values() for r in b})
        return {
            "sequences": sequences,
            "annotators": annotators,
            "timeline": {"bucket": "hour" if hourly else "day", "starts": buckets,
                         "reasons": {r: [per[b].get(r, 0) for b in buckets] for r in reasons}},
            "agreement": {"frames": agreement.frames, "share": agreement.share,
                          "kappa": [k.model_dump() for k in agreement.kappa]},
        }  # fmt: skip


def _working_hours(times: list[datetime]) -> float:
    """Hours spent: sessions of activity split at pauses over SESSION_GAP_S, each at least a minute."""
    if not times:
        return 0.0
    times = sorted(times)
    total, start, last = 0.0, times[0], times[0]
    for t in [*times[1:], None]:
        if t is None or (t - last).total_seconds() > SESSION_GAP_S:
            total += max(60.0, (last - start).total_seconds())
            if t is not None:
                start = t
        if t is not None:
            last = t
    return total / 3600


def _agree(
    slots: list[JobSlot],
    rows: list[Any],
    names: dict[int, str],
    stamps: dict[tuple[int, str, int], str],
    limit: int,
) -> tuple[Agreement, dict[str, dict[str, float]]]:
    said = _verdicts(rows)
    who: dict[int, dict[tuple[str, int], int]] = defaultdict(dict)  # slot -> frame -> annotator
    for slot_id, annotator, seq, frame, *_ in rows:
        who[slot_id].setdefault((seq, frame), annotator)
    by_job: dict[int, list[JobSlot]] = defaultdict(list)
    for slot in slots:
        by_job[slot.job_id].append(slot)
    pairs: list[tuple[int, tuple[str, int], set[str], set[str], int, int]] = []
    jobs = set()
    for job_id, mine in sorted(by_job.items()):
        for a, b in itertools.combinations(sorted(mine, key=lambda x: x.seat), 2):
            for key in sorted(set(said[a.id]) & set(said[b.id])):
                ra, rb = who[a.id][key], who[b.id][key]
                if ra == rb:  # one person in both copies (a lease lost and taken again): not an agreement
                    continue
                pairs.append((job_id, key, said[a.id][key], said[b.id][key], ra, rb))
                jobs.add(job_id)
    reasons = sorted({r for p in pairs for r in p[2] | p[3]})
    kappas = []
    for r in reasons:
        la, lb = [r in p[2] for p in pairs], [r in p[3] for p in pairs]
        kappas.append(ReasonAgreement(reason=r, kappa=kappa(la, lb), frames=len(pairs),
                                      both=sum(x and y for x, y in zip(la, lb, strict=True)),
                                      either=sum(x != y for x, y in zip(la, lb, strict=True))))  # fmt: skip
    differ = [p for p in pairs if p[2] != p[3]]
    return Agreement(
        jobs=sorted(jobs),
        frames=len(pairs),
        agreed=len(pairs) - len(differ),
        share=(len(pairs) - len(differ)) / len(pairs) if pairs else None,
        kappa=kappas,
        disagreements=[
            Disagreement(
                job=j,
                sequence=k[0],
                frame=k[1],
                stamp=stamps.get((j, k[0], k[1]), ""),
                said={names.get(ra, f"#{ra}"): sorted(a), names.get(rb, f"#{rb}"): sorted(b)},
            )
            for j, k, a, b, ra, rb in differ[:limit]
        ],
        disagreements_total=len(differ),
    ), _per_person(pairs, names)


def _per_person(pairs: list[Any], names: dict[int, str]) -> dict[str, dict[str, float]]:
    """Per annotator: the frames compared with another copy, and the share on which they agreed."""
    stats: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for _, _, a, b, ra, rb in pairs:
        for person in (ra, rb):
            stats[names.get(person, f"#{person}")][0] += 1
            stats[names.get(person, f"#{person}")][1] += a == b
    return {n: {"frames": f, "share": ok / f} for n, (f, ok) in stats.items()}
