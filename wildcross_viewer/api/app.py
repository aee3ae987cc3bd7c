"""The web app: FastAPI owns the one origin (REST, the 2D pages, and the 3D view behind /viser/).

:func:`create_app` takes what it serves; :mod:`wildcross_viewer.serve` assembles those parts from the
settings (the dataset, the QA store, the 3D view, a truth scorer for synthetic data).
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import TYPE_CHECKING

import anyio
import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..annotate import OnDemand
from ..annotate.truth import TruthScorer
from ..config import Settings
from ..dataset import Dataset, open_dataset
from ..lru import ByteLRU
from ..qa import Conflict, Forbidden, Invalid, NotFound, QAError, QAStore, Unavailable
from ..render.images import depth_palette
from . import schemas, viser_proxy
from .deps import TOKEN_THREADS, Context, MaybeActor
from .flagging import Flagging
from .guards import BodyLimit, HostGuard, SecurityHeaders
from .routes import docs, qa, qa_jobs, runs, sequences, thumbs, triage, vocabulary
from .work import Busy, WorkPool

if TYPE_CHECKING:
    from ..scene.server import SceneServer

_STATUS = {NotFound: 404, Invalid: 422, Forbidden: 403, Conflict: 409, Unavailable: 503}


def create_app(
    settings: Settings,
    *,
    dataset: Dataset | None = None,
    store: QAStore | None = None,
    annotations: OnDemand | None = None,
    truth: TruthScorer | None = None,
    scene: SceneServer | None = None,
) -> FastAPI:
    """An app serving ``dataset`` (default: opened from ``settings``) with the QA store (default: at
    ``settings.db``), and the 3D view when a ``scene`` is given (it then shares its dataset and its
    annotation service)."""
    app = FastAPI(
        title="wildcross-viewer",
        version=__version__,
        description="Browse WildCross sequences, make depth annotations on demand, and flag bad frames.",
        lifespan=_lifespan,
        docs_url=None,  # ours, offline and under the pages' policy: routes/docs.py
        redoc_url=None,
    )
    if scene is not None:
        dataset, annotations = scene.dataset, scene.annotations
    if dataset is None:
        dataset = open_dataset(settings.dataset_root, follow_symlinks=settings.follow_symlinks, settings=settings)
    store = store or QAStore(settings.db)
    depth_palette()  # matplotlib's table loads with the server, not in the first depth request
    ctx = Context(
        settings=settings,
        dataset=dataset,
        store=store,
        annotations=annotations or OnDemand(settings.annotation_cache_bytes),
        cache=ByteLRU(settings.response_cache_bytes, len),
        listings=ByteLRU(settings.listing_cache_bytes, lambda listing: listing.nbytes),
        decoded=ByteLRU(settings.decoded_cache_bytes, lambda a: int(a.nbytes)),
        flagging=Flagging(dataset, store),
        work=WorkPool(settings.work_threads or None, settings.work_queue),
        renders=WorkPool(settings.work_threads or None, settings.render_queue, name="api-render"),
        truth=truth,
        scene=scene,
    )
    app.state.ctx = ctx
    app.state.bridges = viser_proxy.Bridges(settings.max_3d_clients)  # this app's 3D websockets

    @app.exception_handler(QAError)
    def _qa_error(request: Request, exc: QAError) -> JSONResponse:
        body: dict[str, object] = {"detail": str(exc)}
        if isinstance(exc, Conflict) and exc.current is not None:
            body["current"] = exc.current.model_dump()
        headers = {"Retry-After": "5"} if isinstance(exc, Unavailable) else None
        return JSONResponse(body, status_code=_STATUS.get(type(exc), 400), headers=headers)

    @app.exception_handler(Busy)
    def _busy(request: Request, exc: Busy) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": str(exc.retry_after)})

    @app.exception_handler(RequestValidationError)
    def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # Say which field was wrong and how, without echoing a large or hostile input back.
        errors = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.get("/api/health", response_model=schemas.Health, response_model_exclude_none=True, tags=["health"])
    async def health(who: MaybeActor) -> schemas.Health:
        """Whether the server can take writes (``degraded`` says why not); with a token, what it serves.
        On the event loop, never behind other work."""
        problem = ctx.store.problem()
        h = schemas.Health(status="degraded" if problem else "ok", problem=problem)
        if who is not None:
            h.version, h.dataset, h.sequences = __version__, str(settings.dataset_root), len(ctx.dataset)
            h.database = ctx.store.engine.url.render_as_string(hide_password=True)
        return h

    app.include_router(sequences.router)
    app.include_router(thumbs.router)
    app.include_router(qa.router)
    app.include_router(qa_jobs.router)
    app.include_router(runs.router)
    app.include_router(vocabulary.router)
    app.include_router(triage.router)
    app.include_router(viser_proxy.router())
    app.include_router(docs.router)

    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "POST", "PATCH"],
            allow_headers=["Authorization", "Content-Type", "If-None-Match"],
        )
    if settings.static.is_dir():
        app.mount("/static", StaticFiles(directory=settings.static), name="static")

        @app.get("/", include_in_schema=False)
        def index() -> FileResponse:
            return FileResponse(settings.static / "index.html", headers={"Cache-Control": "no-cache"})

        app.include_router(qa_jobs.pages)  # /progress

        @app.get("/eval", include_in_schema=False)
        def evaluation_page() -> FileResponse:
            return FileResponse(settings.static / "eval.html", headers={"Cache-Control": "no-cache"})

        @app.get("/favicon.ico", include_in_schema=False)
        def favicon() -> FileResponse:  # browsers ask for it whatever the pages link
            return FileResponse(settings.static / "favicon.svg", media_type="image/svg+xml",
                                headers={"Cache-Control": "public, max-age=86400"})  # fmt: skip

    # Outermost last: the Host is checked first, then the body's size, before anything else runs; the
    # security headers go on every answer, those refusals included.
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(HostGuard, allowed_names=settings.allowed_names)
    app.add_middleware(SecurityHeaders)

    return app


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    # The quick requests' thread pool (a token's lookup, the store's calls): AnyIO's default of 40 threads,
    # all wanting one interpreter lock, spent a third more CPU per request under 50 annotators than a
    # handful, and every request waited longer (the limiter is the event loop's, so it is set here).
    anyio.to_thread.current_default_thread_limiter().total_tokens = app.state.ctx.settings.request_threads
    app.state.token_threads = anyio.CapacityLimiter(TOKEN_THREADS)
    access = logging.getLogger("uvicorn.access")  # configured by uvicorn by now
    redact = viser_proxy.RedactPairingCodes()
    access.addFilter(redact)
    yield
    access.removeFilter(redact)
    app.state.ctx.work.shutdown()
    app.state.ctx.renders.shutdown()
