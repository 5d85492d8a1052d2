"""JSON text as ``json.dumps(value, indent=2)`` writes it, byte for byte, at the C encoder's
speed: with an indent, the standard library encodes in Python (~17 us per report of a
``simulate --json`` train, more than the compiled run of that pulse); without one, in C. Every
container whose members are all scalars (or empty containers) is encoded in one C call, its
separator carrying the newline and the indent of its depth; the rest is laid out here."""

from __future__ import annotations

import json
import json.encoder
from collections.abc import Callable

INDENT = '  '
"""The indent of one level (``indent=2``)."""

_FLAT_ENCODERS: dict[int, Callable[[object], str]] = {}


def _flat_encoder(depth: int) -> Callable[[object], str]:
    """The C encoder whose item separator is a newline and the indent of members at ``depth``,
    made once per depth (``JSONEncoder.encode`` makes one per call: ~5 us, a third of a
    report). No circular check: a flat container holds no container to revisit."""
    encode = _FLAT_ENCODERS.get(depth)
    if encode is None:
        separator = ',\n' + INDENT * (depth + 1)
        make = json.encoder.c_make_encoder
        if make is None:
            encode = json.JSONEncoder(separators=(separator, ': ')).encode
        else:
            chunks = make(None, json.JSONEncoder().default, json.encoder.encode_basestring_ascii,
                          None, ': ', separator, False, False, True)

            def encode(value: object) -> str:
                return ''.join(chunks(value, 0))
        _FLAT_ENCODERS[depth] = encode
    return encode


_CONTAINERS = (dict, list, tuple)


def _all_flat(members) -> bool:
    """Whether every member is a scalar or an empty container (the types looked at once)."""
    if not any(issubclass(kind, _CONTAINERS) for kind in set(map(type, members))):
        return True
    return not any(len(m) for m in members if isinstance(m, _CONTAINERS))


def indented_json(value: object, depth: int = 0) -> str:
    """``json.dumps(value, indent=2)`` (its text at nesting ``depth``: lines after the first
    indented by ``depth`` levels). A string's newlines are escaped in JSON, so a literal newline
    in the text is always the layout's."""
    is_dict = isinstance(value, dict)
    if not (is_dict or isinstance(value, (list, tuple))) or len(value) == 0:
        return json.dumps(value)
    members = value.values() if is_dict else value
    if is_dict and not all(issubclass(kind, str) for kind in set(map(type, value))):
        return json.dumps(value, indent=len(INDENT)).replace('\n', '\n' + INDENT * depth)
    opening, closing = ('{', '}') if is_dict else ('[', ']')
    pad, close = '\n' + INDENT * (depth + 1), '\n' + INDENT * depth
    if _all_flat(members):
        inner = _flat_encoder(depth)(value)[1:-1]
    elif is_dict:
        inner = (',' + pad).join(f'{json.dumps(key)}: {indented_json(member, depth + 1)}'
                                 for key, member in value.items())
    else:
        inner = (',' + pad).join(indented_json(member, depth + 1) for member in value)
    return opening + pad + inner + close + closing
