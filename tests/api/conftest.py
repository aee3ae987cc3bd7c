"""The app most API tests talk to: the sample, a fresh SQLite QA database, no 3D view."""

from __future__ import annotations

import pytest

from tests.utils.server import local_client
from wildcross_viewer.config import Settings
from wildcross_viewer.serve import build_app


@pytest.fixture()
def app(sample_root, tmp_path):
    return build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.sqlite3'}"), with_3d=False)


@pytest.fixture()
def client(app):
    return local_client(app)
