"""The server assembled from settings: the dataset, the QA store, the on-demand annotation service, a
truth scorer when the dataset is synthetic, the 3D view, and the app that serves them on one origin.

The command line's ``serve`` and the tests build it the same way, here.
"""

from __future__ import annotations

import asyncio
import gc
from collections.abc import MutableMapping
from typing import Any

from fastapi import FastAPI

from .annotate import OnDemand
from .annotate.truth import TruthScorer
from .api.app import create_app
from .api.flagging import Flagging
from .config import Settings
from .dataset import Dataset, open_dataset
from .qa import QAStore


def truth_scorer(dataset: Dataset) -> TruthScorer | None:
    """The exact-truth scorer of a synthetic dataset (one made by ``make-sample``), None for real data."""
    if not (dataset.root / "sample.json").is_file():
        return None
    from .synth.fidelity import scorer_for  # the forest generator: only for synthetic data

    return scorer_for(dataset.root)


def build_app(
    settings: Settings, *, with_3d: bool = True, dataset: Dataset | None = None, store: QAStore | None = None
) -> FastAPI:
    """The app for ``settings``; with ``with_3d`` the viser server too (stop it with ``stop(app)``)."""
    if dataset is None:
        dataset = open_dataset(settings.dataset_root, follow_symlinks=settings.follow_symlinks, settings=settings)
    store = store or QAStore(settings.db)
    annotations = OnDemand(settings.annotation_cache_bytes)
    scene = None
    if with_3d:
        from .scene.server import SceneServer  # viser: only when the 3D view runs

        scene = SceneServer(
            dataset,
            annotations=annotations,
            flags=Flagging(dataset, store),
            reasons=store.reasons,
            budget=settings.point_budget,
            fine_budget=settings.fine_budget,
            map_cache_bytes=settings.map_cache_bytes,
        )
    return create_app(
        settings, dataset=dataset, store=store, annotations=annotations, truth=truth_scorer(dataset), scene=scene
    )


def stop(app: FastAPI) -> None:
    """Stop what the app runs besides itself (the 3D view's server)."""
    scene = app.state.ctx.scene
    if scene is not None:
        scene.stop()


def warm_routes(app: FastAPI) -> None:
    """Build the routing tables FastAPI builds on the first request (each route's parameters analysed, its
    schemas made: 0.4–0.8 s on a quiet machine): here, before the address is given out, not in the first
    visitor's page load. One request for a path nothing answers walks every route (a 404, no handler runs)."""
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET", "scheme": "http",
             "path": "/.warm", "raw_path": b"/.warm", "query_string": b"", "root_path": "", "headers": [],
             "client": ("127.0.0.1", 0), "server": ("127.0.0.1", 0)}  # fmt: skip

    async def receive() -> MutableMapping[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: MutableMapping[str, Any]) -> None:
        pass

    asyncio.run(app.router(scope, receive, send))


def settle_heap() -> None:
    """Keep what start-up made out of the garbage collector's full passes: the dataset's index, the routes'
    schemas and the libraries live as long as the server. Otherwise the first full pass, set off by the
    first burst of requests, walked all of it while every request waited (0.16–0.3 s for 50 at once), and
    every later full pass again."""
    gc.collect()
    gc.freeze()
