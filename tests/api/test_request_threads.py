"""The quick requests run on a few threads, as many as the settings say, however many arrive at once."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.utils.server import Server


def _threads(pid: int) -> int:
    """The threads alive in process ``pid`` (Linux)."""
    return len(list(Path(f"/proc/{pid}/task").iterdir()))


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts a process's threads in /proc (Linux)")
def test_a_burst_of_requests_waits_for_the_configured_request_threads(sample_root, tmp_path):
    env = {"WILDCROSS_REQUEST_THREADS": "3"}
    with Server(sample_root, f"sqlite:///{tmp_path / 'qa.sqlite3'}", extra=["--no-3d"], env=env) as server:

        def client(k: int) -> list[int]:
            with httpx.Client(base_url=server.url, timeout=60) as c:
                # A frame's flags and the reasons: answered in the request threads (database calls).
                return [c.get("/api/flags", params={"frame": k % 50}).status_code for _ in range(10)] + [
                    c.get("/api/reasons").status_code
                ]

        before = _threads(server.proc.pid)  # its own threads; no request has needed one yet
        with ThreadPoolExecutor(32) as pool:
            statuses = [s for answers in pool.map(client, range(64)) for s in answers]
        assert statuses == [200] * len(statuses)  # every one answered, none refused
        added = _threads(server.proc.pid) - before  # idle request threads live on for 10 s
        assert 1 <= added <= 3, f"{added} request threads for a limit of 3"
