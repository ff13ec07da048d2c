"""Fuzz ``swarmrt validate``: mutated scenario files are accepted or refused in one line.

Starting from the shipped topologies, hypothesis mutates either the parsed table (delete a key,
replace a value by a random TOML value of another type, insert a random key, duplicate a table)
or the text (truncate, flip or insert characters, duplicate or delete lines). Whatever comes out,
``validate`` must exit 0, or exit 2 with exactly one line on stderr naming the file — never a
traceback, never a hang (a per-example deadline and a test timeout).

The validate command runs in-process through typer's CliRunner. ``SWARMRT_FUZZ_EXAMPLES`` sets
the number of examples (default 250).
"""

from __future__ import annotations

import json
import math
import os
import random
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import pytest
import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from swarmrt import cli

ROOT = Path(__file__).resolve().parent.parent
SEEDS = {p.name: p.read_text(encoding="utf-8")
         for p in sorted((ROOT / "topologies").glob("*.toml"))}
EXAMPLES = int(os.environ.get("SWARMRT_FUZZ_EXAMPLES", "250"))
KEYS = ["id", "role", "pose", "offset", "dt", "duration", "shape", "v", "omega", "edges", "robots",
        "sim", "reference", "leader", "follower", "estimator", "graph", "faults", "kind", "agent",
        "k1", "gamma", "x", "[/]", "é", ""]


# --- a TOML writer (inline tables and arrays: every value on one line) -------------------------


def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)  # ASCII escapes would split emoji in surrogates


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dumps(table: dict[str, Any]) -> str:
    """``table`` as TOML; lists of tables become [[name]] blocks, other tables [name] blocks."""
    head, tail = [], []
    for k, v in table.items():
        if isinstance(v, dict):
            tail.append(f"[{_key(k)}]")
            tail.extend(f"{_key(a)} = {_value(b)}" for a, b in v.items())
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tail.append(f"[[{_key(k)}]]")
                tail.extend(f"{_key(a)} = {_value(b)}" for a, b in x.items())
        else:
            head.append(f"{_key(k)} = {_value(v)}")
    return "\n".join(head + tail) + "\n"


# --- mutations --------------------------------------------------------------------------------

toml_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=12),  # no lone surrogates
    st.sampled_from(["R0", "R1", "R0->R1", "R1->R0", "R0->R0", "expr", "circle", "leader",
                     "follower", "pd", "kanayama", "cos(t)", "1/(t-1)", "t**t**t", "__import__",
                     "leader.py:X", "delay", "9" * 400, "1e999", "(-t)**0.5", "floor(t)**t"]),
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(KEYS), inner,
                                                                  max_size=3),
    max_leaves=8,
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _parent(root: Any, path: tuple) -> Any:
    node = root
    for p in path[:-1]:
        node = node[p]
    return node


def mutate_table(data: st.DataObject, table: dict[str, Any]) -> None:
    paths = _paths(table)
    op = data.draw(st.sampled_from(["delete", "replace", "insert", "duplicate"]), label="op")
    if op == "insert" or not paths:
        containers = [(), *(p for p in paths if isinstance(_get(table, p), dict))]
        where = data.draw(st.sampled_from(containers), label="into")
        _get(table, where)[data.draw(st.sampled_from(KEYS), label="key")] = data.draw(toml_values)
        return
    rnd = random.Random(data.draw(st.integers(0, 2**32 - 1), label="rnd-seed"))
    path = paths[rnd.randrange(len(paths))]
    parent = _parent(table, path)
    if op == "delete":
        del parent[path[-1]]
    elif op == "replace":
        parent[path[-1]] = data.draw(toml_values, label="value")
    elif op == "duplicate" and isinstance(parent, list):
        parent.append(json.loads(json.dumps(parent[path[-1]], allow_nan=True)))
    else:
        parent[path[-1]] = [parent[path[-1]], parent[path[-1]]]


def _get(root: Any, path: tuple) -> Any:
    node = root
    for p in path:
        node = node[p]
    return node


NOISE = "[]{}\"'=.,#\n\\ -_>0123456789eEtRinaf"


def mutate_text(data: st.DataObject, text: str) -> str:
    op = data.draw(st.sampled_from(["truncate", "flip", "insert", "dup_lines", "del_line"]),
                   label="text-op")
    if not text:
        return data.draw(st.text(max_size=20), label="text")
    # positions from a seeded Random: hypothesis favours small integers (0 = an empty file)
    rnd = random.Random(data.draw(st.integers(0, 2**32 - 1), label="rnd-seed"))
    i = rnd.randrange(len(text))
    if op == "truncate":
        return text[:i]
    if op == "flip":
        c = data.draw(st.sampled_from(NOISE) | st.characters(), label="c")
        return text[:i] + c + text[i + 1 :]
    if op == "insert":
        return text[:i] + data.draw(st.text(NOISE, max_size=8), label="s") + text[i:]
    lines = text.split("\n")
    j = rnd.randrange(len(lines))
    if op == "del_line":
        return "\n".join(lines[:j] + lines[j + 1 :])
    k = rnd.randint(j, min(len(lines), j + 8))
    return "\n".join(lines[:k] + lines[j:k] + lines[k:])  # a duplicated block (tables, keys)


# --- the property -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def validate_app() -> typer.Typer:
    """An app holding only ``cli.validate`` (the same function and error path as ``swarmrt
    validate``): CliRunner rebuilds the click command on every call, and the full app's costs
    ~40 ms a time."""
    one = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    one.command()(cli.validate)
    return one


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory(prefix="swarmrt-fuzz-") as d:
        yield Path(d)


@pytest.mark.timeout(240)
@settings(max_examples=EXAMPLES, deadline=2000, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.sampled_from(sorted(SEEDS)), data=st.data())
def test_validate_never_crashes(
    validate_app: typer.Typer, workdir: Path, seed: str, data: st.DataObject
) -> None:
    text = SEEDS[seed]
    for _ in range(data.draw(st.integers(1, 3), label="rounds")):
        if data.draw(st.booleans(), label="structural"):
            try:
                table = tomllib.loads(text)
            except tomllib.TOMLDecodeError:
                text = mutate_text(data, text)
                continue
            mutate_table(data, table)
            text = dumps(table)
        else:
            text = mutate_text(data, text)
    path = workdir / "fuzzed.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    res = CliRunner().invoke(validate_app, [str(path)])
    assert res.exit_code in (0, 2), f"exit {res.exit_code}: {res.exception!r}\n{text}"
    assert "Traceback" not in res.stderr
    if res.exit_code == 0:
        assert res.stderr == "" and "ok —" in res.stdout
    else:
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1, res.stderr
        assert lines[0].startswith("error: ") and "fuzzed.toml" in lines[0], lines[0]
