"""The QA store: flags, reviews, audit and releases on SQLite (embedded, WAL) or PostgreSQL (a team).

Every write is one transaction that also appends to the audit log; a rejected attempt (a stale version, a
role or state the life cycle refuses, a duplicate) is audited too. The connection and transactions are in
:mod:`.core`.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import json
import secrets
from collections.abc import Callable
from typing import Any

from sqlalchemy import bindparam, func, select, text, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from . import lifecycle
from .core import (
    AUDIT,
    EDITABLE,
    FLAGS,
    TRIAGE,
    Actor,
    Conflict,
    FlagInput,
    Forbidden,
    Invalid,
    NotFound,
    QAError,
    Unavailable,
    token_hash,
)
from .exchange import ExchangePart
from .jobs import JobsPart
from .models import (
    DECISIONS,
    FLAG_STATUSES,
    ROLES,
    Annotator,
    AuditEntry,
    Flag,
    Reason,
    Release,
    Review,
    TriageFrame,
    plain,
    utcnow,
)
from .records import (
    AnnotatorRecord,
    AuditRecord,
    Decision,
    FlagDetail,
    FlagRecord,
    ReasonRecord,
    ReleaseFrame,
    ReleaseRecord,
    ReleaseSummary,
    ReviewRecord,
    ReviewResult,
    TriageInput,
    TriageRecord,
)

__all__ = ["Actor", "Conflict", "FlagInput", "Forbidden", "Invalid", "NotFound", "QAError", "QAStore", "Unavailable"]


_BY_TOKEN = select(Annotator.id, Annotator.name, Annotator.role).where(
    Annotator.token_hash == bindparam("hash"), Annotator.active
)


_OPEN_COVERING = (
    select(Flag, Annotator.name, Reason.label)
    .join(Annotator, Flag.created_by == Annotator.id, isouter=True)
    .join(Reason, Flag.reason_code == Reason.code, isouter=True)
    .where(Flag.sequence == bindparam("sequence"), Flag.reason_code == bindparam("reason"), Flag.status == "open",
           Flag.frame_start <= bindparam("start"), Flag.frame_end >= bindparam("end"), Flag.id != bindparam("id"))
    .limit(1)
)  # fmt: skip


@functools.cache  # one per set of filters given: 32 at most
def _flag_queries(filters: tuple[str, ...]) -> tuple[Any, Any]:
    """A page of flags (newest first, each with its creator's name; Core rows, not ORM objects: the page asks
    for a frame's flags on every frame a person steps to) and their count, for these filters, prebuilt."""
    f = FLAGS.c
    conditions = {
        "created_by": [f.created_by == bindparam("created_by")],
        "sequence": [f.sequence == bindparam("sequence")],
        "status": [f.status == bindparam("status")],
        "reason": [f.reason_code == bindparam("reason")],
        "frame": [f.frame_start <= bindparam("frame"), f.frame_end >= bindparam("frame")],
    }
    where = [c for name in filters for c in conditions[name]]
    page = (
        select(FLAGS, Annotator.name.label("created_by_name"))
        .outerjoin(Annotator, f.created_by == Annotator.id)
        .where(*where)
        .order_by(f.created_at.desc(), f.id)
        .offset(bindparam("offset"))
        .limit(bindparam("limit"))
    )
    return page, select(func.count()).select_from(FLAGS).where(*where)


class QAStore(JobsPart, ExchangePart):
    """The one facade: annotators, reasons, flags, reviews, audit, releases and triage here; jobs, agreement
    and progress in :mod:`.jobs`; export and import in :mod:`.exchange`. One store per process;
    thread-safe (a session per call)."""

    # ------------------------------------------------------------------------------------ annotators
    def add_annotator(self, name: str, role: str) -> tuple[AnnotatorRecord, str]:
        """Create an annotator; returns it and its token, which is stored only as a hash."""
        if role not in ROLES:
            raise Invalid(f"role must be one of {', '.join(ROLES)}, got {role!r}")
        if not name.strip():
            raise Invalid("an annotator needs a name")
        token = secrets.token_urlsafe(32)
        try:
            with self._tx(write=True) as s:
                a = Annotator(name=name.strip(), role=role, token_hash=token_hash(token))
                s.add(a)
                s.flush()
                s.add(AuditEntry(action="add_annotator", entity="annotator", entity_id=str(a.id),
                                 after={"name": a.name, "role": role}))  # fmt: skip
                out = AnnotatorRecord(id=a.id, name=a.name, role=role, active=True)
        except IntegrityError as e:
            known = {a.name: a for a in self.annotators()}.get(name.strip())
            if known is not None and not known.active:
                raise Conflict(f"{name!r} was revoked; to let them in again with a new token: wildcross-viewer "
                               f"annotators reissue {name}") from e  # fmt: skip
            raise Conflict(f"an annotator called {name!r} exists already (a lost token: wildcross-viewer "
                           f"annotators reissue {name})") from e  # fmt: skip
        return out, token

    def reissue_annotator(self, name: str) -> tuple[AnnotatorRecord, str]:
        """A new token for ``name`` (lost, or revoked): the old one is refused from now on, the name, role,
        flags and history stay. Audited."""
        token = secrets.token_urlsafe(32)
        with self._tx(write=True) as s:
            a = s.scalar(select(Annotator).where(Annotator.name == name))
            if a is None:
                raise NotFound(f"no annotator {name!r}")
            was = a.active
            a.token_hash, a.active = token_hash(token), True
            s.add(AuditEntry(action="reissue_annotator", entity="annotator", entity_id=str(a.id),
                             before={"name": a.name, "active": was},
                             after={"name": a.name, "active": True}))  # fmt: skip
            return AnnotatorRecord(id=a.id, name=a.name, role=a.role, active=True), token

    def authenticate(self, token: str) -> Actor | None:
        """Who holds this token, asked of the database every time: a revoked token stops at once, even
        when another process (``annotators revoke``) revoked it. One indexed lookup, prebuilt, straight on
        the driver: every request with a token makes it."""
        row = self._read_row(_BY_TOKEN, {"hash": token_hash(token)})
        return Actor(*row) if row else None

    def revoke_annotator(self, name: str) -> AnnotatorRecord:
        """Stop ``name``'s token from working. The annotator stays (their flags and the audit log name
        them); the revocation is audited."""
        with self._tx(write=True) as s:
            a = s.scalar(select(Annotator).where(Annotator.name == name))
            if a is None:
                raise NotFound(f"no annotator {name!r}")
            if a.active:
                a.active = False
                s.add(
                    AuditEntry(
                        action="revoke_annotator",
                        entity="annotator",
                        entity_id=str(a.id),
                        before={"name": a.name, "active": True},
                        after={"name": a.name, "active": False},
                    )
                )
            return AnnotatorRecord(id=a.id, name=a.name, role=a.role, active=False)

    def annotators(self) -> list[AnnotatorRecord]:
        with self._tx() as s:
            return [AnnotatorRecord(id=a.id, name=a.name, role=a.role, active=a.active)
                    for a in s.scalars(select(Annotator).order_by(Annotator.id))]  # fmt: skip

    # --------------------------------------------------------------------------------------- reasons
    def reasons(self) -> list[ReasonRecord]:
        with self._tx() as s:
            rows = s.scalars(
                select(Reason).where(Reason.active).order_by(Reason.shortcut.is_(None), Reason.shortcut, Reason.code)
            )
            return [
                ReasonRecord(code=r.code, label=r.label, description=r.description, shortcut=r.shortcut) for r in rows
            ]

    def add_reason(
        self, actor: Actor, code: str, label: str, description: str = "", shortcut: int | None = None
    ) -> ReasonRecord:
        if not actor.can("admin"):
            raise Forbidden("adding a reason needs the admin role")
        try:
            with self._tx(write=True) as s:
                s.add(Reason(code=code, label=label, description=description, shortcut=shortcut, active=True))
                s.add(AuditEntry(actor_id=actor.id, action="add_reason", entity="reason", entity_id=code,
                                 after={"label": label, "shortcut": shortcut}))  # fmt: skip
        except IntegrityError as e:
            raise Conflict(f"reason {code!r} or shortcut {shortcut} exists already") from e
        return ReasonRecord(code=code, label=label, description=description, shortcut=shortcut)

    # ----------------------------------------------------------------------------------------- flags
    def create_flag(self, actor: Actor, f: FlagInput) -> tuple[FlagRecord, bool]:
        """Store a flag; returns it and whether it was new. Posting the same id and content again
        returns the stored flag (idempotent); the same id with other content is a Conflict."""
        _check_range(f.frame_start, f.frame_end, f.t_start, f.t_end)
        fields = {
            "sequence": f.sequence,
            "frame_start": f.frame_start,
            "frame_end": f.frame_end,
            "stamp_start": f.stamp_start,
            "stamp_end": f.stamp_end,
            "t_start": f.t_start,
            "t_end": f.t_end,
            "reason_code": f.reason,
            "note": f.note,
            "source": f.source,
        }
        self._require_reason(f.reason)
        now = utcnow()
        row = {"id": f.id, **fields, "status": "open", "version": 1, "created_by": actor.id, "created_at": now,
               "updated_at": now}  # fmt: skip
        after = {k: plain(v) for k, v in row.items()}
        try:
            # The hot path of a busy QA session: plain INSERTs, no ORM, the lock held only for them.
            with self._tx(write=True) as s:
                self._refuse_duplicate(s, f.id, f.sequence, f.reason, f.frame_start, f.frame_end)
                self._mark_job_frames(s, actor, f.id, f.sequence, f.frame_start, f.frame_end)
                conn = s.connection()  # Core statements on the tables: the ORM's bulk path costs more
                conn.execute(FLAGS.insert(), row)
                conn.execute(AUDIT.insert(), {"at": now, "actor_id": actor.id, "action": "create", "entity": "flag",
                                              "entity_id": f.id, "before": None, "after": after})  # fmt: skip
            return FlagRecord.model_validate(after), True
        except IntegrityError:  # the id exists: a retry of this very flag, or a clash
            pass
        except Conflict as dup:
            # A duplicate is not stored, but in a job it is a verdict: the second copy's holder said the
            # same as the open flag there (agreement counts it).
            if dup.current is not None and dup.current.id != f.id:
                with self._tx(write=True) as s:
                    self._mark_job_frames(s, actor, dup.current.id, f.sequence, f.frame_start, f.frame_end)
            raise
        with self._tx() as s:
            existing = s.get(Flag, f.id)
            current = existing.as_dict() if existing else None
        if current is not None and current["created_by"] != actor.id:  # not a retry: someone else's flag
            raise Conflict(f"flag id {f.id} is another annotator's flag: make a new id", _record(current))
        if current is not None and all(current[k] == v for k, v in fields.items()):
            return FlagRecord.model_validate(current), False
        raise Conflict(f"flag id {f.id} is already used by a different flag", _record(current))

    def _refuse_duplicate(self, s: Session, flag_id: str, sequence: str, reason: str, start: int, end: int) -> None:
        """A Conflict when an open flag of another id already covers these frames with this reason: a
        second one would be counted twice and reviewed twice. Asked on every write that leaves a flag open
        with its frames or reason (a create, an edit, a reopen), in the writing transaction: SQLite's
        writers are one at a time (BEGIN IMMEDIATE); on PostgreSQL a lock on the sequence and reason, held
        to the commit, makes the check and the write one step."""
        if not self.is_sqlite:
            digest = hashlib.sha1(f"{sequence}\0{reason}".encode()).digest()
            s.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": int.from_bytes(digest[:8], "big", signed=True)})
        args = {"sequence": sequence, "reason": reason, "start": start, "end": end, "id": flag_id}
        row = s.execute(_OPEN_COVERING, args).first()
        if row is None:
            return
        flag, name, label = row
        frames = f"frame {start}" if start == end else f"frames {start}–{end}"
        raise Conflict(  # the reason as people read it (the page shows this message as it is)
            f"{sequence} {frames} already has an open flag “{label or reason}” (by {name or '?'}, {flag.id})",
            FlagRecord.model_validate({**flag.as_dict(), "created_by_name": name}),
        )

    def get_flag(self, flag_id: str) -> FlagDetail:
        with self._tx() as s:
            row = s.execute(
                select(Flag, Annotator.name)
                .join(Annotator, Flag.created_by == Annotator.id, isouter=True)
                .where(Flag.id == flag_id)
            ).first()
            if row is None:
                raise NotFound(f"no flag {flag_id}")
            flag, name = row
            reviews = [
                ReviewRecord(id=r.id, reviewer_id=r.reviewer_id, decision=r.decision, comment=r.comment,
                             created_at=plain(r.created_at), evidence=r.evidence)
                for r in s.scalars(select(Review).where(Review.flag_id == flag_id).order_by(Review.id))
            ]  # fmt: skip
            return FlagDetail(**flag.as_dict(), created_by_name=name, reviews=reviews)

    def list_flags(
        self,
        *,
        sequence: str | None = None,
        status: str | None = None,
        reason: str | None = None,
        frame: int | None = None,
        created_by: int | None = None,
        offset: int = 0,
        limit: int = 100,
    ) -> tuple[list[FlagRecord], int]:
        """Flags matching the filters, newest first, and how many match in all; each with its creator's
        name."""
        given = {"created_by": created_by, "sequence": sequence or None, "status": status or None,
                 "reason": reason or None, "frame": frame}  # fmt: skip
        filters = tuple(name for name, value in given.items() if value is not None)
        page, count = _flag_queries(filters)
        params = {name: given[name] for name in filters}
        with self._read_connection() as conn:
            rows = conn.execute(page, {**params, "offset": offset, "limit": limit})
            flags = [FlagRecord.model_validate({k: plain(v) for k, v in row._mapping.items()}) for row in rows]
            if offset == 0 and len(flags) < limit:  # the whole of it is here: no need to count
                return flags, len(flags)
            return flags, int(conn.scalar(count, params) or 0)

    def update_flag(self, actor: Actor, flag_id: str, version: int, changes: dict[str, Any]) -> FlagRecord:
        """Change a flag if ``version`` is the one stored (optimistic concurrency) and the life cycle
        (:mod:`.lifecycle`) allows it: a status is reached by its action (withdraw, reopen, a decision),
        any other change is an edit. Refusals (Forbidden, Conflict) are audited."""
        bad = sorted(set(changes) - set(EDITABLE))
        if bad:
            raise Invalid(f"cannot change {', '.join(bad)}; editable: {', '.join(EDITABLE)}")
        actions: list[lifecycle.Action] = []
        if "status" in changes:
            if changes["status"] not in FLAG_STATUSES:
                raise Invalid(f"status must be one of {', '.join(FLAG_STATUSES)}")
            actions.append(lifecycle.ACTION_TO[changes["status"]])
        if set(changes) - {"status"}:
            actions.append("edit")
        with self._tx(write=True) as s:
            flag = s.get(Flag, flag_id)
            if flag is None:
                raise NotFound(f"no flag {flag_id}")
            before = flag.as_dict()
            refused, stale = self._refusal(actor, before, actions), False
            if refused is None and flag.version != version:
                refused, stale = (
                    Conflict(
                        f"flag {flag_id} is at version {flag.version}, not {version}: reload it and retry",
                        _record(before),
                    ),
                    True,
                )
            if refused is None:
                merged = {**before, **changes}
                _check_range(merged["frame_start"], merged["frame_end"], merged["t_start"], merged["t_end"])
                if "reason_code" in changes:
                    self._require_reason(changes["reason_code"])
                moved = {"status", "reason_code", "frame_start", "frame_end"} & set(changes)
                if merged["status"] == "open" and moved:  # the no-two-open-duplicates rule, on every write
                    try:
                        self._refuse_duplicate(s, flag_id, merged["sequence"], merged["reason_code"],
                                               merged["frame_start"], merged["frame_end"])  # fmt: skip
                    except Conflict as dup:
                        refused = dup
            if refused is None:
                done = s.execute(
                    update(Flag)
                    .where(Flag.id == flag_id, Flag.version == version)
                    .values(**changes, version=version + 1, updated_at=utcnow())
                )
                if getattr(done, "rowcount", 0) == 1:
                    s.refresh(flag)
                    after = flag.as_dict()
                    s.add(AuditEntry(actor_id=actor.id, action="update", entity="flag", entity_id=flag_id,
                                     before=before, after=after))  # fmt: skip
                    return FlagRecord.model_validate(after)
                # a writer on another connection got there first
                refused, stale = (
                    Conflict(f"flag {flag_id} changed meanwhile: reload it and retry", _record(before)),
                    True,
                )
            s.add(AuditEntry(actor_id=actor.id, action="update_rejected" if stale else "refused", entity="flag",
                             entity_id=flag_id, before=before,
                             after={"version": version, "changes": changes, "why": str(refused)}))  # fmt: skip
        raise refused

    def review_flag(
        self,
        actor: Actor,
        flag_id: str,
        decision: Decision,
        comment: str = "",
        evidence: dict[str, Any] | None = None,
    ) -> ReviewResult:
        """A reviewer confirms, rejects or marks fixed an open flag; its status follows (the life cycle).
        ``evidence`` is recorded with the decision (for "fixed": the frames' triage scores and the remade
        variant's error stats, measured before: not while holding the write). Refusals are audited, whoever
        asked."""
        if decision not in lifecycle.DECISIONS:
            raise Invalid(f"decision must be one of {', '.join(lifecycle.DECISIONS)}, got {decision!r}")
        with self._tx(write=True) as s:
            flag = s.get(Flag, flag_id)
            if flag is None:
                raise NotFound(f"no flag {flag_id}")
            before = flag.as_dict()
            refused = self._refusal(actor, before, [decision])
            if refused is None:
                flag.status = DECISIONS[decision]
                flag.version += 1
                flag.updated_at = utcnow()
                found = evidence if decision == "fixed" else None
                review = Review(flag_id=flag_id, reviewer_id=actor.id, decision=decision, comment=comment,
                                evidence=found)  # fmt: skip
                s.add(review)
                s.flush()
                after = flag.as_dict()
                s.add(AuditEntry(actor_id=actor.id, action="review", entity="flag", entity_id=flag_id, before=before,
                                 after={**after, "decision": decision, "comment": comment}))  # fmt: skip
                return ReviewResult(
                    id=review.id, flag=FlagRecord.model_validate(after), decision=decision, comment=comment,
                    evidence=found,
                )  # fmt: skip
            s.add(AuditEntry(actor_id=actor.id, action="refused", entity="flag", entity_id=flag_id, before=before,
                             after={"decision": decision, "comment": comment, "why": str(refused)}))  # fmt: skip
        raise refused

    @staticmethod
    def _refusal(actor: Actor, flag: dict[str, Any], actions: list[lifecycle.Action]) -> QAError | None:
        """Why ``actor`` may not take these actions on ``flag`` now (the life cycle's 403, then 409)."""
        owner = flag["created_by"] == actor.id
        for action in actions:
            if not lifecycle.may(actor.role, owner, action):
                who = " or ".join(lifecycle.RULES[action].who)
                return Forbidden(f"'{action}' is for: {who}; {actor.name} is {actor.role}" + ("" if owner else
                                 " and did not make this flag"))  # fmt: skip
        for action in actions:
            if flag["status"] not in lifecycle.RULES[action].from_states:
                allowed = ", ".join(lifecycle.RULES[action].from_states)
                return Conflict(
                    f"cannot {'mark fixed' if action == 'fixed' else action} a {flag['status']} flag (only: {allowed})",
                    _record(flag),
                )
        return None

    # ----------------------------------------------------------------------------------------- audit
    def audit_refusal(self, actor: Actor, method: str, path: str, why: str) -> None:
        """Write down a request refused before it reached the store (a role the route needs). A database
        that cannot take it now does not turn the refusal into another error."""
        try:
            with self._tx(write=True) as s:
                s.add(AuditEntry(actor_id=actor.id, action="refused", entity="route", entity_id=path[-64:],
                                 after={"method": method, "path": path[:1000], "why": why}))  # fmt: skip
        except Unavailable:
            pass

    def audit(
        self, *, entity_id: str | None = None, actor_id: int | None = None, offset: int = 0, limit: int = 100
    ) -> list[AuditRecord]:
        q = select(AuditEntry, Annotator.name).outerjoin(Annotator, AuditEntry.actor_id == Annotator.id)
        if entity_id:
            q = q.where(AuditEntry.entity_id == entity_id)
        if actor_id is not None:
            q = q.where(AuditEntry.actor_id == actor_id)
        with self._tx() as s:
            rows = s.execute(q.order_by(AuditEntry.id.desc()).offset(offset).limit(limit))
            return [
                AuditRecord(id=e.id, at=plain(e.at), actor_id=e.actor_id, actor=name, action=e.action,
                            entity=e.entity, entity_id=e.entity_id, before=e.before, after=e.after)
                for e, name in rows
            ]  # fmt: skip

    # -------------------------------------------------------------------------------------- releases
    def create_release(
        self,
        actor: Actor,
        filter: dict[str, Any],
        expand: Callable[[FlagRecord], list[tuple[str, str, int]]],
    ) -> ReleaseRecord:
        """Freeze the confirmed-bad frames matching ``filter`` (``sequences``, ``reasons``: lists) into an
        immutable release. ``expand`` turns a flag into its frames, as (sequence, stamp, index).
        The SHA-256 is of the canonical JSON (sorted keys, no spaces) of ``{"filter", "frames"}``."""
        if not actor.can("reviewer"):
            raise Forbidden("releases need the reviewer role")
        with self._tx(write=True) as s:
            filt, listed = _release_frames(s, filter, expand)
            digest = release_digest(filt, listed)
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(["sequence", "stamp", "index", "reasons", "flags"])
            for e in listed:
                w.writerow([e["sequence"], e["stamp"], e["index"], ";".join(e["reasons"]), ";".join(e["flags"])])
            rel = Release(created_by=actor.id, filter=filt, frames=listed, csv=buf.getvalue(), sha256=digest,
                          count=len(listed))  # fmt: skip
            s.add(rel)
            s.flush()
            s.add(AuditEntry(actor_id=actor.id, action="create_release", entity="release", entity_id=str(rel.id),
                             after={"filter": filt, "count": len(listed), "sha256": digest}))  # fmt: skip
            return _release_dict(rel)

    def preview_release(
        self, filter: dict[str, Any], expand: Callable[[FlagRecord], list[tuple[str, str, int]]]
    ) -> int:
        """How many frames a release with ``filter`` would list now (nothing is stored)."""
        with self._tx() as s:
            return len(_release_frames(s, filter, expand)[1])

    def get_release(self, release_id: int) -> ReleaseRecord:
        with self._tx() as s:
            rel = s.get(Release, release_id)
            if rel is None:
                raise NotFound(f"no release {release_id}")
            return _release_dict(rel)

    def releases(self) -> list[ReleaseSummary]:
        with self._tx() as s:
            return [
                ReleaseSummary.model_validate(_release_dict(r).model_dump(exclude={"frames", "csv"}))
                for r in s.scalars(select(Release).order_by(Release.id.desc()))
            ]

    # ---------------------------------------------------------------------------------------- triage
    def put_triage(self, dataset: str, measures_key: str, rows: list[TriageInput]) -> None:
        """Store (or replace) frames' triage results; a "looks fine" mark stays. Machine output, not audited."""
        if not rows:
            return
        now = utcnow()
        values = [{**r.model_dump(), "dataset": dataset, "measures_key": measures_key, "updated_at": now} for r in rows]
        stmt = (sqlite.insert if self.is_sqlite else postgresql.insert)(TRIAGE)
        kept = ("dataset", "sequence", "stamp", "fine_by", "fine_at")
        stmt = stmt.on_conflict_do_update(
            index_elements=["dataset", "sequence", "stamp"],
            set_={c.name: stmt.excluded[c.name] for c in TRIAGE.columns if c.name not in kept},
        )
        with self._tx(write=True) as s:
            for k in range(0, len(values), 500):
                s.connection().execute(stmt, values[k : k + 500])

    def triage_frames(
        self,
        dataset: str,
        *,
        sequence: str | None = None,
        frames: tuple[int, int] | None = None,
        measures_key: str | None = None,
        with_measures: bool = True,
    ) -> list[TriageRecord]:
        """Stored triage results of ``dataset`` (of one sequence, its frames ``frames[0]``–``frames[1]``,
        those made with ``measures_key``), in sequence and frame order."""
        q = select(TriageFrame).where(TriageFrame.dataset == dataset)
        if sequence is not None:
            q = q.where(TriageFrame.sequence == sequence)
        if frames is not None:
            q = q.where(TriageFrame.frame >= frames[0], TriageFrame.frame <= frames[1])
        if measures_key is not None:
            q = q.where(TriageFrame.measures_key == measures_key)
        with self._tx() as s:
            rows = s.scalars(q.order_by(TriageFrame.sequence, TriageFrame.frame, TriageFrame.stamp))
            return [_triage_record(r, with_measures) for r in rows]

    def triage_scores(self, dataset: str, sequence: str) -> list[tuple[int, float, list[str]]]:
        """(frame, score, reasons) of a sequence's scored frames in frame order: the timeline, lean."""
        t = TRIAGE.c
        q = (
            select(t.frame, t.score, t.reasons)
            .where(t.dataset == dataset, t.sequence == sequence, t.frame.is_not(None))
            .order_by(t.frame)
        )
        with self._tx() as s:
            return [(int(f), float(v), list(r)) for f, v, r in s.execute(q)]

    def triage_counts(self, dataset: str) -> tuple[int, int]:
        """How many frames of ``dataset`` are scored, and how many of them were marked "looks fine"."""
        t = TRIAGE.c
        q = select(func.count(), func.count(t.fine_at)).where(t.dataset == dataset)
        with self._tx() as s:
            scored, fine = s.execute(q).one()
            return int(scored), int(fine)

    def triage_frame(self, dataset: str, sequence: str, stamp: str) -> TriageRecord:
        with self._tx() as s:
            row = s.get(TriageFrame, (dataset, sequence, stamp))
            if row is None:
                raise NotFound(f"no triage result for {sequence} {stamp}: run `wildcross-viewer triage` on the dataset")
            return _triage_record(row, True)

    def triage_queue(
        self, dataset: str, *, sequence: str | None = None, min_score: float = 0.0, offset: int = 0, limit: int = 50
    ) -> tuple[list[TriageRecord], int]:
        """The suspects: frames scoring at least ``min_score``, worst first, leaving out those marked "looks
        fine" and those a flag covers (unless it was withdrawn); and how many there are in all."""
        flagged = (
            select(Flag.id)
            .where(
                Flag.sequence == TriageFrame.sequence,
                Flag.frame_start <= TriageFrame.frame,
                Flag.frame_end >= TriageFrame.frame,
                Flag.status != "withdrawn",
            )
            .exists()
        )
        q = select(TriageFrame).where(
            TriageFrame.dataset == dataset, TriageFrame.score >= min_score, TriageFrame.fine_at.is_(None), ~flagged
        )
        if sequence is not None:
            q = q.where(TriageFrame.sequence == sequence)
        with self._tx() as s:
            total = s.scalar(select(func.count()).select_from(q.subquery())) or 0
            order = (TriageFrame.score.desc(), TriageFrame.sequence, TriageFrame.frame, TriageFrame.stamp)
            rows = s.scalars(q.order_by(*order).offset(offset).limit(limit))
            return [_triage_record(r, False) for r in rows], int(total)

    def mark_triage_fine(self, actor: Actor, dataset: str, sequence: str, stamp: str) -> TriageRecord:
        """A person looked at a suspect and found it fine: it leaves the queue. Audited."""
        if not actor.can("annotator"):
            raise Forbidden(f"marking a frame needs the annotator role; {actor.name} is {actor.role}")
        with self._tx(write=True) as s:
            row = s.get(TriageFrame, (dataset, sequence, stamp))
            if row is None:
                raise NotFound(f"no triage result for {sequence} {stamp}")
            if row.fine_at is None:
                row.fine_by, row.fine_at = actor.id, utcnow()
                s.add(AuditEntry(actor_id=actor.id, action="triage_fine", entity="triage",
                                 entity_id=f"{sequence}/{stamp}"[:64],
                                 after={"sequence": sequence, "stamp": stamp, "frame": row.frame, "score": row.score,
                                        "signals": row.signals}))  # fmt: skip
            s.flush()
            return _triage_record(row, False)

    # ------------------------------------------------------------------------------------ diagnostics
    def integrity_check(self) -> str:
        """``"ok"``, or what the database says is wrong."""
        with self.engine.connect() as conn:
            if self.is_sqlite:
                rows = [r[0] for r in conn.exec_driver_sql("PRAGMA integrity_check")]
                fk = list(conn.exec_driver_sql("PRAGMA foreign_key_check"))
                return "ok" if rows == ["ok"] and not fk else f"{rows} foreign keys: {fk}"
            orphans = conn.execute(text("SELECT count(*) FROM flags f LEFT JOIN reasons r ON f.reason_code = r.code "
                                        "WHERE r.code IS NULL")).scalar()  # fmt: skip
            return "ok" if not orphans else f"{orphans} flag(s) with unknown reasons"


def _release_frames(
    s: Session, filter: dict[str, Any], expand: Callable[[FlagRecord], list[tuple[str, str, int]]]
) -> tuple[dict[str, list[str]], list[dict[str, Any]]]:
    """The canonical filter and the frames of the confirmed flags matching it, in release order."""
    filt = {"sequences": sorted(filter.get("sequences") or []), "reasons": sorted(filter.get("reasons") or [])}
    q = select(Flag).where(Flag.status == "confirmed")
    if filt["sequences"]:
        q = q.where(Flag.sequence.in_(filt["sequences"]))
    if filt["reasons"]:
        q = q.where(Flag.reason_code.in_(filt["reasons"]))
    flags = [FlagRecord.model_validate(f.as_dict()) for f in s.scalars(q)]
    frames: dict[tuple[str, str], dict[str, Any]] = {}
    for f in flags:
        for sequence, stamp, index in expand(f):
            entry = frames.setdefault(
                (sequence, stamp),
                {"sequence": sequence, "stamp": stamp, "index": index, "reasons": set(), "flags": set()},
            )
            entry["reasons"].add(f.reason_code)
            entry["flags"].add(f.id)
    listed = [
        {**e, "reasons": sorted(e["reasons"]), "flags": sorted(e["flags"])}
        for e in sorted(frames.values(), key=lambda e: (e["sequence"], e["index"], e["stamp"]))
    ]
    return filt, listed


def release_digest(filt: dict[str, Any], frames: list[dict[str, Any]]) -> str:
    canonical = json.dumps({"filter": filt, "frames": frames}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _release_dict(rel: Release) -> ReleaseRecord:
    return ReleaseRecord(
        id=rel.id,
        created_at=plain(rel.created_at),
        created_by=rel.created_by,
        filter=rel.filter,
        count=rel.count,
        sha256=rel.sha256,
        frames=[ReleaseFrame.model_validate(f) for f in rel.frames],
        csv=rel.csv,
    )


def _triage_record(row: TriageFrame, with_measures: bool) -> TriageRecord:
    return TriageRecord(
        dataset=row.dataset, sequence=row.sequence, frame=row.frame, stamp=row.stamp, score=row.score,
        signals=row.signals, reasons=row.reasons, summary=row.summary,
        measures=row.measures if with_measures else {}, measures_key=row.measures_key,
        updated_at=plain(row.updated_at), fine_by=row.fine_by, fine_at=plain(row.fine_at) if row.fine_at else None,
    )  # fmt: skip


def _record(flag: dict[str, Any] | None) -> FlagRecord | None:
    return FlagRecord.model_validate(flag) if flag is not None else None


def _check_range(frame_start: int, frame_end: int, t_start: float, t_end: float) -> None:
    if frame_start < 0 or frame_end < frame_start:
        raise Invalid(f"frame range {frame_start}–{frame_end} is empty or negative")
    if t_end < t_start:
        raise Invalid(f"time range {t_start}–{t_end} ends before it starts")
