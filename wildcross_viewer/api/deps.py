"""What routes depend on, as ``Annotated`` aliases: the app's context, the current annotator and their
role, read access, a sequence by name."""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import anyio
import anyio.to_thread
from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool

from ..annotate import OnDemand
from ..annotate.truth import TruthScorer
from ..config import Settings
from ..dataset import Dataset, Sequence
from ..lru import ByteLRU
from ..qa import Actor, QAStore

if TYPE_CHECKING:
    from ..scene.server import SceneServer
    from .flagging import Flagging
    from .work import WorkPool


@dataclass
class Context:
    """Everything a request may use; one per app."""

    settings: Settings
    dataset: Dataset
    store: QAStore
    annotations: OnDemand
    cache: ByteLRU[str, bytes]  # encoded responses (images), shared by all clients
    listings: ByteLRU[str, Any]  # sequences' frame lists as JSON (routes.sequences.FrameListing)
    decoded: ByteLRU[str, Any]  # decoded frame files (numpy arrays), for the pixel readout
    flagging: Flagging
    work: WorkPool  # expensive requests, bounded
    renders: WorkPool  # the shipped images' colouring and encoding: quick, many at once for a team, bounded
    truth: TruthScorer | None = None  # scores annotations against a synthetic dataset's exact truth
    scene: SceneServer | None = None  # the 3D view; None when serving without it


# The dependencies below are async: FastAPI runs a plain ``def`` dependency in its thread pool, and the hop
# costs more than a dict lookup. Only a token's lookup, a database call, goes there.


async def _context(request: Request) -> Context:
    ctx: Context = request.app.state.ctx
    return ctx


ContextDep = Annotated[Context, Depends(_context)]
_bearer = HTTPBearer(auto_error=False)


# The page's pictures are <img> elements, which cannot send a token: a page that has one asks for this
# cookie (PUT /api/session), and reads (GET, HEAD) that bring no token are made as its holder. Never writes:
# a cookie goes with requests another site's page starts (SameSite=Strict, and writes need the header).
READ_COOKIE = "wcv-read"
READ_METHODS = ("GET", "HEAD")


# Threads of their own for a token's lookup (a fraction of a millisecond), which nearly every request makes:
# it never queues behind the store's slower calls in the request threads, so a cached image or the frame
# list, answered on the event loop once the token is known, waits for no write.
TOKEN_THREADS = 2


async def _authenticate(request: Request, ctx: Context, token: str) -> Actor | None:
    # Off the event loop: each database call lets go of the interpreter lock, and under load the loop then
    # waited for the busy request threads to hand it back, on every request with a token.
    limiter: anyio.CapacityLimiter | None = getattr(request.app.state, "token_threads", None)
    return await anyio.to_thread.run_sync(ctx.store.authenticate, token, limiter=limiter)


async def _optional_actor(
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)], ctx: ContextDep, request: Request
) -> Actor | None:
    if creds is None:
        cookie = request.cookies.get(READ_COOKIE) if request.method in READ_METHODS else None
        # A revoked or unknown cookie reads as nobody: where reads are open the page reads on.
        return await _authenticate(request, ctx, cookie) if cookie else None
    actor = await _authenticate(request, ctx, creds.credentials)
    if actor is None:
        raise HTTPException(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})
    return actor


MaybeActor = Annotated[Actor | None, Depends(_optional_actor)]


async def _actor(who: MaybeActor) -> Actor:
    if who is None:
        raise HTTPException(
            401, "this needs a token: Authorization: Bearer <token>", headers={"WWW-Authenticate": "Bearer"}
        )
    return who


CurrentActor = Annotated[Actor, Depends(_actor)]


def _role(required: str) -> Callable[..., Coroutine[Any, Any, Actor]]:
    async def check(who: CurrentActor, ctx: ContextDep, request: Request) -> Actor:
        if not who.can(required):
            why = f"this needs the {required} role; {who.name} is {who.role}"
            # Every refusal is audited, those at the route too (off the event loop: it is a write).
            await run_in_threadpool(ctx.store.audit_refusal, who, request.method, request.url.path, why)
            raise HTTPException(403, why)
        return who

    return check


AnnotatorActor = Annotated[Actor, Depends(_role("annotator"))]
ReviewerActor = Annotated[Actor, Depends(_role("reviewer"))]
AdminActor = Annotated[Actor, Depends(_role("admin"))]


async def reader(who: MaybeActor, ctx: ContextDep) -> Actor | None:
    """Reads are open on a loopback address; elsewhere they need a token, unless --public-read."""
    if who is None and ctx.settings.reads_need_token:
        raise HTTPException(401, "reads need a token on this server", headers={"WWW-Authenticate": "Bearer"})
    return who


async def _sequence(name: str, ctx: ContextDep) -> Sequence:
    seq = ctx.dataset.sequences.get(name)
    if seq is None:
        known = ", ".join(ctx.dataset.sequences) or "none"
        raise HTTPException(404, f"no sequence {name!r} (the dataset has {known})")
    return seq


SequenceDep = Annotated[Sequence, Depends(_sequence)]
