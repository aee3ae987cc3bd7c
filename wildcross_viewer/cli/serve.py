"""``serve``: the REST API, the 2D pages and the 3D view on one origin."""

from __future__ import annotations

import argparse
import socket
from typing import TYPE_CHECKING

from ._common import add_follow_symlinks, port, whole

if TYPE_CHECKING:
    from ..config import Settings

NAME = "serve"
HELP = "the web viewer and QA page (REST API, 2D pages, 3D view)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..config import DEFAULT_POINT_BUDGET

    # No defaults here: an option not given leaves the environment (WILDCROSS_*) and the settings file in charge.
    p.add_argument("root", nargs="?", help="dataset root (default: the bundled sample)")
    p.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=port, help="port (default 8000; 0: any free one)")
    p.add_argument("--db", help="QA database: a file (SQLite; default: per-user) or postgresql+psycopg://USER@HOST/DB")
    p.add_argument(
        "--public-read",
        action="store_true",
        default=None,
        help="on a non-loopback address, allow reads without a token",
    )
    p.add_argument("--cors-origin", action="append", help="allow this browser origin (default: CORS closed)")
    p.add_argument(
        "--allowed-host", action="append", help="a name this server is reached by, besides its addresses (repeatable)"
    )
    p.add_argument("--no-3d", action="store_true", help="do not start the 3D view (viser)")
    p.add_argument("--runs", help="stored evaluation runs to browse at /eval (default: the per-user runs folder)")
    p.add_argument(
        "--point-budget",
        type=whole(1000),
        help=f"map points a browser gets at first (default {DEFAULT_POINT_BUDGET:,}: a first 3D scene under 10 MB)",
    )
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"),
                   help="what the server logs (default info: a line per request)")  # fmt: skip
    add_follow_symlinks(p)


def listen(host: str, port: int) -> socket.socket:
    """The server's socket, bound and listening: a port in use or an address that is not this machine's
    is said before anything is written (an admin's one-time token would otherwise be spent)."""
    from ._common import UserError

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as e:
        raise UserError(f"--host {host}: not an address or name of this machine ({e})") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(2048)
    except OSError as e:
        sock.close()
        if e.errno in (98, 48):  # EADDRINUSE (Linux, macOS)
            raise UserError(f"port {port} on {host} is in use (another server?): choose another with --port") from None
        raise UserError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    return sock


def run(args: argparse.Namespace) -> int:
    from ._common import UserError, existing_root, settings_of

    root = existing_root(args.root)  # said at once, before the heavy imports below
    settings = settings_of(
        root=root,
        db=args.db,
        host=args.host,
        port=args.port,
        public_read=args.public_read,
        cors_origins=tuple(args.cors_origin) if args.cors_origin else None,
        allowed_hosts=tuple(args.allowed_host) if args.allowed_host else None,
        runs=args.runs,
        point_budget=args.point_budget,
        follow_symlinks=args.follow_symlinks or None,
    )
    if not (settings.static / "index.html").is_file():
        raise UserError(f"this installation has no web pages (looked in {settings.static}): reinstall wildcross-viewer")
    sock = listen(settings.host, settings.port)
    try:
        return _serve(settings, sock, with_3d=not args.no_3d, log_level=args.log_level)
    finally:
        sock.close()


def _serve(settings: Settings, sock: socket.socket, *, with_3d: bool, log_level: str) -> int:
    import sys

    import uvicorn

    from ..config import MAX_BROWSER_MESSAGE, is_loopback
    from ..index import describe_index
    from ..serve import build_app, settle_heap, stop, warm_routes
    from ._common import open_root, open_store

    dataset = open_root(str(settings.dataset_root), follow_symlinks=settings.follow_symlinks, settings=settings)
    store = open_store(settings)
    app = build_app(settings, with_3d=with_3d, dataset=dataset, store=store)
    try:  # the 3D view's server runs from here on: whatever happens, it is stopped
        warm_routes(app)
        host, bound = settings.host, sock.getsockname()[1]
        print(f"dataset:  {settings.dataset_root} ({len(dataset)} sequences)")
        print(f"database: {store.engine.url.render_as_string(hide_password=True)}")
        if not store.annotators() and is_loopback(host):
            _, token = store.add_annotator("admin", "admin")
            print(f"no annotators yet: made 'admin' (role admin). Its token, shown only now: {token}")
            print("  paste it into the page's token box; more: wildcross-viewer annotators add NAME --role annotator")
        if settings.reads_need_token:
            print("not a loopback address: reads need a token too (pass --public-read to open them)")
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        print(f"runs:     {settings.runs} (the failure browser at /eval)")
        print("\n".join(describe_index(dataset)))  # from the index, or what to run to have one
        settle_heap()  # last: what start-up made, the admin's first token included
        print(f"open http://{shown}:{bound}/", flush=True)
        # Expensive work and the request threads hold the interpreter lock between their calls out of Python,
        # and the event loop waits for it after each of its own (every socket read and write): handing it over
        # every 0.2 ms instead of every five keeps health, listings and flag writes quick meanwhile (under 50
        # annotators, a sixth more requests/s and the images' p95 two fifths lower than with every millisecond).
        sys.setswitchinterval(0.0002)
        # The only websocket is the 3D view's: a browser's message larger than it ever sends is refused
        # from its header, before uvicorn assembles it.
        config = uvicorn.Config(app, log_level=log_level, ws_max_size=MAX_BROWSER_MESSAGE)
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        stop(app)
        dataset.close()
    return 0
