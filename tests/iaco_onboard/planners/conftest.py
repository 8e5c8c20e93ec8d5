"""Fixtures for the planner tests: the literature INDEX.tsv rows."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

RULE_COLUMNS = {"cornercut": "octile_cornercut", "nosqueeze": "octile_nosqueeze",
                "strict": "octile_strict", "4conn": "4conn"}


def index_rows(maps_dir: Path) -> list[dict]:
    lines = (maps_dir / "literature" / "INDEX.tsv").read_text(encoding="utf-8").splitlines()
    head = lines[0].split("\t")
    rows = []
    for ln in lines[1:]:
        if not ln.strip():
            continue
        d = dict(zip(head, ln.split("\t")))
        d["start"] = ast.literal_eval(d["start(r,c)"])
        d["goal"] = ast.literal_eval(d["goal(r,c)"])
        rows.append(d)
    return rows


@pytest.fixture(scope="session")
def literature_index(maps_dir) -> list[dict]:
    """INDEX.tsv rows with parsed ``start``/``goal``; '-' optimum = unreachable."""
    return index_rows(maps_dir)
