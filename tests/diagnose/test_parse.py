"""Robust parsing of ranked causes from messy language-model answers."""

from __future__ import annotations

import json

import pytest

from rapt.diagnose import load_taxonomy, parse_ranking
from rapt.errors import ConfigError

TAX = load_taxonomy()


@pytest.mark.parametrize("text,want", [
    ('{"ranking": [{"id": 5, "reasoning": "jump"}, {"id": 7}, {"id": 6}]}', [5, 7, 6]),
    ("Sure! Here you go:\n```json\n{'ranking': [{'id': '12', 'reasoning': 'weak'}, {'id': 13},]}\n```",
     [12, 13]),
    ('Thinking... {"causes": [{"category": "Class 2"}, {"class": 1}, {"name": "Frozen sensor"}]} done',
     [2, 1, 6]),
    ("1. 5 - bias on one channel\n2. 7 - scaling\n3. 4 - noise", [5, 7, 4]),
    ("Most likely: Sensor bias or drift. Then Frozen sensor. Maybe category #9.", [5, 6, 9]),
    ('[3, 99, 3, 2, 1]', [3, 2, 1]),
])
def test_parses_messy_answers(text, want):
    """Ids come out in order, unknown ids and duplicates dropped."""
    assert [r["id"] for r in parse_ranking(text, TAX)] == want


def test_unparseable_gives_empty():
    """No id or name in the answer gives an empty ranking (the caller falls back)."""
    assert parse_ranking("I cannot tell.", TAX) == []


def test_user_taxonomy_replaces_default(tmp_path):
    """A JSON list of names becomes the taxonomy with ids 1..N; bad files name the fix."""
    p = tmp_path / "tax.json"
    p.write_text(json.dumps(["Slip", {"name": "Sensor glitch", "description": "bad reading"}]))
    tax = load_taxonomy(p)
    assert [(c.id, c.key) for c in tax] == [(1, "slip"), (2, "sensor_glitch")]
    p.write_text("{oops")
    with pytest.raises(ConfigError, match="JSON list"):
        load_taxonomy(p)


def test_default_taxonomy_has_21_unique_classes():
    """21 classes with unique ids and keys."""
    assert len(TAX) == 21 and len({c.key for c in TAX}) == 21 and [c.id for c in TAX] == list(range(1, 22))
