"""YAML and JSON files from users (recipes, `--*-config` files), read as untrusted input.

A recipe is meant to be shared, so its file is as untrusted as an XML base model. Three
things can make a parser or a walk over its result hang or crash where the size cap alone
does not help: YAML aliases (a few hundred bytes of nested `&b [*a, *a, ...]` expand to 1e8
values once walked), deep nesting (`[[[[...]]]]` thousands deep exhausts Python's recursion
in PyYAML's composer, in `json` and in any walk over the result), and recursive aliases (a
value that contains itself). Every file is therefore checked before it is built into Python
objects: its nesting depth from the parser's event stream (which is iterative), and, where it
has aliases, the number of values and the depth it expands to. Shared anchors stay legal
(the generated paper recipes use them), within bounds that no real recipe approaches.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from dynshift.core.errors import DynshiftError
from dynshift.core.files import read_bounded

MAX_DOCUMENT_BYTES = 2**20
MAX_DEPTH = 32  # the shipped recipes nest 5 levels deep
MAX_VALUES = 200_000  # once aliases are expanded; the largest shipped recipe has 1098

_JSON_STRING = re.compile(rb'"(?:\\.|[^"\\])*"', re.DOTALL)


def load_yaml(path: Path, what: str, limit: int = MAX_DOCUMENT_BYTES) -> Any:
    """A YAML file's content, or a one-line error naming `what` and the problem."""
    return parse_yaml(read_bounded(Path(path), limit, what), f"{what} {path}")


def load_json(path: Path, what: str, limit: int = MAX_DOCUMENT_BYTES) -> Any:
    """A JSON file's content, or a one-line error naming `what` and the problem."""
    return parse_json(read_bounded(Path(path), limit, what), f"{what} {path}")


def parse_yaml(data: bytes, where: str) -> Any:
    """Parses YAML bytes within the depth and expansion bounds (see the module's docstring)."""
    import yaml

    # libyaml where PyYAML has it: a 1 MB document parses in 0.02 s instead of 2 s
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        text = data.decode("utf-8")
        aliases = _scan_events(yaml.parse(text, Loader=loader), where)
        if aliases:
            _check_expansion(yaml.compose(text, Loader=loader), where)
        return yaml.load(text, Loader=loader)
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = " ".join(str(exc).split())
        if "exceeded maximum nesting depth" in reason:  # libyaml's own cap (1000), met first
            raise DynshiftError(f"{where} nests deeper than {MAX_DEPTH} levels") from None
        raise DynshiftError(f"{where} is not valid YAML: {reason}") from None


def parse_json(data: bytes, where: str) -> Any:
    """Parses JSON bytes within the depth bound, before `json` recurses into them."""
    depth = deepest = 0
    for byte in _JSON_STRING.sub(b"", data):
        if byte in b"[{":
            depth += 1
            deepest = max(deepest, depth)
        elif byte in b"]}":
            depth -= 1
    if deepest > MAX_DEPTH:
        raise DynshiftError(f"{where} nests deeper than {MAX_DEPTH} levels")
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DynshiftError(f"{where} is not valid JSON: {exc}") from None


def _scan_events(events: Any, where: str) -> int:
    """Checks the nesting depth and the plain value count; returns the number of aliases."""
    import yaml

    depth = values = aliases = 0
    for event in events:
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise DynshiftError(f"{where} nests deeper than {MAX_DEPTH} levels")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
        if isinstance(event, yaml.NodeEvent):
            values += 1
            if values > MAX_VALUES:
                raise DynshiftError(f"{where} holds more than {MAX_VALUES} values")
    return aliases


def _check_expansion(root: Any, where: str) -> None:
    """Counts values and depth as aliases expand them, without recursion and without
    expanding: each node is measured once (post-order over the node graph)."""
    if root is None:
        return
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            kids = _children(node)
            size[key] = 1 + sum(size[id(k)] for k in kids)
            depth[key] = 1 + max((depth[id(k)] for k in kids), default=0)
            on_path.discard(key)
            if size[key] > MAX_VALUES:
                raise DynshiftError(f"{where}: its aliases expand to more than {MAX_VALUES} values")
            if depth[key] > MAX_DEPTH + 1:
                raise DynshiftError(
                    f"{where}: its aliases nest deeper than {MAX_DEPTH} levels once expanded"
                )
            continue
        if key in size:
            continue
        on_path.add(key)
        stack.append((node, True))
        for kid in _children(node):
            if id(kid) in on_path:
                raise DynshiftError(f"{where}: an alias refers to a value that contains it")
            if id(kid) not in size:
                stack.append((kid, False))


def _children(node: Any) -> list[Any]:
    import yaml

    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []
