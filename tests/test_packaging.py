"""The distribution ships every package of the source tree: a non-editable install (the Docker
image, a wheel) has only what setup.cfg's ``packages`` lists, so a subpackage left out there
imports in a checkout and fails in the image."""

from __future__ import annotations

import configparser
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_source_package_is_listed_in_setup_cfg():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    listed = set(cfg["options"]["packages"].split())
    mapping = dict(line.split(" = ") for line in cfg["options"]["package_dir"].strip().splitlines())
    found = set()
    for name, folder in mapping.items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            if "__pycache__" in rel.parts:
                continue
            found.add(".".join((name, *rel.parts)))     # the mapped folders do not nest
    missing = sorted(found - listed)
    assert not missing, f"packages missing from setup.cfg's packages list: {missing}"
    assert not sorted(listed - found), f"listed but not in the tree: {sorted(listed - found)}"
