"""The package's layering (docs/ARCHITECTURE.md): each package imports only the ones below it."""

from __future__ import annotations

import ast
from pathlib import Path

import wildcross_viewer

ROOT = Path(wildcross_viewer.__file__).parent
ALLOWED: dict[str, set[str]] = {
    "config": set(),
    "lru": set(),
    "registry": set(),
    "render": {"config"},
    "qa": set(),
    "cluster": set(),
    "dataset": {"config", "lru", "cluster"},
    "annotate": {"dataset", "lru", "config", "cluster", "registry"},
    "evaluation": {"dataset", "cluster", "config", "registry"},
    "synth": {"dataset", "annotate", "config", "cluster", "lru"},
    "triage": {"annotate", "cluster", "config", "dataset", "qa"},
    "scene": {"annotate", "dataset", "evaluation", "qa", "render", "lru", "config", "registry"},
    "api": {"annotate", "dataset", "evaluation", "qa", "render", "scene", "triage", "lru", "config"},
    "index": {"annotate", "cluster", "config", "dataset"},
    "serve": {"annotate", "api", "config", "dataset", "index", "qa", "scene", "synth"},
    "cli": {"annotate", "cluster", "config", "dataset", "evaluation", "index", "qa", "serve", "synth", "triage"},
}


def _imports(path: Path) -> set[str]:
    """The package's top-level parts this module imports (absolute or relative)."""
    module = path.relative_to(ROOT).with_suffix("").parts
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = list(module[: len(module) - node.level])
                target = [*base, *(node.module.split(".") if node.module else [])]
                names = [target] if target else [[a.name] for a in node.names]
            elif node.module and node.module.startswith("wildcross_viewer"):
                names = [node.module.split(".")[1:]]
            else:
                continue
            found |= {n[0] for n in names if n and n[0] in ALLOWED}  # not the root package's __version__
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("wildcross_viewer.")}
    return found


def test_every_package_imports_only_the_layers_below_it():
    wrong = []
    for path in sorted(ROOT.rglob("*.py")):
        part = path.relative_to(ROOT).parts[0].removesuffix(".py")
        if part == "__init__":
            continue
        assert part in ALLOWED, f"{part} is not in the layering table: add it (and to docs/ARCHITECTURE.md)"
        for used in _imports(path) - {part}:
            if used not in ALLOWED[part]:
                wrong.append(f"{path.relative_to(ROOT)} imports {used}")
    assert not wrong, "\n".join(wrong)
