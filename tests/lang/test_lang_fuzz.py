"""Fuzzing: corrupted skills must fail with a CpmError (never another exception) or compile.

Seeded mutations of the shipped skills (text and bytes), and Hypothesis-generated token soup.
Whatever is accepted must also survive the formatter's round trip.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpmlang.errors import CpmError
from cpmlang.lang import format_skill, load_skill, load_skill_source, parse

from .conftest import SHIPPED

TOKENS = [
    "skill", "extends", "optional", "required", "drop", "override", "weight",
    "(", ")", ",", "{", "}", '"', '"text"', "#", "\n", " ", "\t",
    "align", "tilt", "facing_up", "contain", "touch", "place", "algn",
    "rim", "body", "handle", "bottom", "head", "tip", "spout",
    "F", "A", "B", "pour", "safe_place", "pour_no_handle",
    "2.0", "-1", "0", "1e999", ".5", "*", ";", "\\", "é", "\x00", "\r", "\ufeff",
]  # fmt: skip
CHARS = '(){},"#\\*;:=.-+0123456789 \n\tabcFAé\x00\r[]'


def mutate(text: str, rng: random.Random) -> str:
    """One to three random edits of ``text``: characters, tokens, lines."""
    for _ in range(rng.randint(1, 3)):
        kind = rng.randrange(9)
        pos = rng.randrange(len(text) + 1)
        if kind == 0 and text:  # delete a character
            text = text[:pos] + text[pos + 1 :]
        elif kind == 1:  # insert a character
            text = text[:pos] + rng.choice(CHARS) + text[pos:]
        elif kind == 2:  # insert a token
            text = text[:pos] + rng.choice(TOKENS) + text[pos:]
        elif kind == 3 and text:  # delete a span
            text = text[:pos] + text[pos + rng.randint(1, 12) :]
        elif kind == 4:  # truncate
            text = text[:pos]
        else:
            lines = text.split("\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if kind == 5:  # duplicate a line
                lines.insert(i, lines[j])
            elif kind == 6:  # delete a line
                del lines[i]
            elif kind == 7:  # swap two lines
                lines[i], lines[j] = lines[j], lines[i]
            else:  # replace a word with a token
                words = lines[i].split(" ")
                words[rng.randrange(len(words))] = rng.choice(TOKENS)
                lines[i] = " ".join(words)
            text = "\n".join(lines) if lines else ""
    return text


def check_text(text: str, path: str, registry) -> None:
    try:
        graph = load_skill_source(text, path, registry)
    except CpmError as error:
        assert isinstance(error.render(), str) and error.render()
        return
    assert graph.constraints
    ast = parse(text, path)
    assert parse(format_skill(ast), path) == ast


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_text_mutations(path, registry):
    rng = random.Random(f"cpm-fuzz-{path.stem}")  # seeded: a failure reproduces
    original = path.read_text(encoding="utf-8")
    count = max(1200 // len(SHIPPED), 300)
    for _ in range(count):
        check_text(mutate(original, rng), str(path), registry)


def test_byte_mutations_through_files(registry, tmp_path):
    rng = random.Random("cpm-fuzz-bytes")
    for index in range(200):
        source = SHIPPED[index % len(SHIPPED)]
        data = bytearray(source.read_bytes())
        for _ in range(rng.randint(1, 3)):
            pos = rng.randrange(len(data) + 1)
            data[pos:pos] = bytes([rng.randrange(256)])
        target = tmp_path / source.name
        target.write_bytes(bytes(data))
        try:
            load_skill(target, registry)
        except CpmError as error:
            assert error.render()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(TOKENS), max_size=40))
def test_token_soup(registry, tokens):
    check_text(" ".join(tokens), "soup.cpm", registry)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(TOKENS), max_size=12), st.integers(0, 4))
def test_token_soup_inside_a_valid_skill(registry, tokens, line):
    lines = SHIPPED[0].read_text(encoding="utf-8").split("\n")
    lines.insert(min(line, len(lines)), " ".join(tokens))
    check_text("\n".join(lines), str(SHIPPED[0]), registry)
