"""What Foxglove's and Lichtblick's JSON-schema parser accepts, re-stated for the tests.

The rules, as that parser applies them to a channel's ``jsonschema`` (our own wording):

1. The root, and every nested object, has ``"type": "object"``; its fields are its
   ``properties``.
2. A field with ``oneOf`` is an enumeration: every alternative must carry a numeric ``const``
   (its name in ``title``).
3. Otherwise a field's ``type`` is exactly one of the strings ``boolean``, ``string`` (with no
   ``contentEncoding`` but ``base64``), ``number``, ``integer``, ``object`` (rule 1 again) or
   ``array``. A list of types (``["number", "null"]``), ``null`` or a missing type is refused,
   and with it the whole channel: none of its fields can be plotted.
4. An array's ``items`` has one ``type``: ``boolean``, ``string`` (no ``contentEncoding``),
   ``number``, ``integer`` or ``object`` (rule 1 again). Anything else is refused.

The project adds its own rule on top: every property is listed in ``required``, so that
a reader may rely on each field being there.

``fields`` returns what the parser makes of a valid schema: each message path a plot can name
(``key``, ``key[i]``, ``obj.key``) with its type, which the layout test checks panels against.
"""

from __future__ import annotations

import math
from typing import Any

PLAIN = {"boolean", "string", "number", "integer"}


def schema_errors(schema: dict[str, Any], name: str = "") -> list[str]:
    """Every rule a schema breaks, as ``path: what``; empty when the parser accepts it."""
    errors: list[str] = []
    _object(schema, name or str(schema.get("title", "")), errors)
    return errors


def _object(schema: dict[str, Any], where: str, errors: list[str]) -> None:
    if schema.get("type") != "object":
        errors.append(f"{where}: expected type object, got {schema.get('type')!r}")
        return
    properties = schema.get("properties", {})
    missing = set(properties) - set(schema.get("required", []))
    if missing:
        errors.append(f"{where}: not required: {sorted(missing)}")
    for key, field in properties.items():
        _field(field, f"{where}.{key}", errors)


def _field(field: dict[str, Any], where: str, errors: list[str]) -> None:
    if isinstance(field.get("oneOf"), list):
        if not all(isinstance(alt.get("const"), (int, float)) for alt in field["oneOf"]):
            errors.append(f"{where}: oneOf alternatives must have number values")
        return
    kind = field.get("type")
    if kind == "object":
        _object(field, where, errors)
    elif kind == "array":
        items = field.get("items", {})
        item_kind = items.get("type")
        if item_kind == "object":
            _object(items, f"{where}[]", errors)
        elif not isinstance(item_kind, str) or item_kind not in PLAIN:
            errors.append(f"{where}: unsupported type {item_kind!r} for array item")
        elif item_kind == "string" and "contentEncoding" in items:
            errors.append(f"{where}: contentEncoding for array item")
    elif not isinstance(kind, str) or kind not in PLAIN:
        errors.append(f"{where}: unsupported type {kind!r}")
    elif kind == "string" and field.get("contentEncoding") not in (None, "base64"):
        errors.append(f"{where}: unsupported contentEncoding")


def fields(schema: dict[str, Any], prefix: str = "") -> dict[str, str]:
    """Message paths of a valid schema and their type (``number``, ``integer``, ``string``, ...).

    An array of known length (``minItems == maxItems``) gives one path per element, ``key[i]``.
    """
    out: dict[str, str] = {}
    for key, field in schema.get("properties", {}).items():
        path = f"{prefix}{key}"
        if isinstance(field.get("oneOf"), list):
            out[path] = "integer"
        elif field.get("type") == "object":
            out.update(fields(field, path + "."))
        elif field.get("type") == "array":
            out[path] = "array"
            n = field.get("maxItems")
            if n is not None and n == field.get("minItems"):
                for i in range(n):
                    out[f"{path}[{i}]"] = field["items"]["type"]
        else:
            out[path] = field["type"]
    return out


def message_errors(message: Any, schema: dict[str, Any], where: str = "") -> list[str]:
    """Where a decoded JSON message does not match its (valid) schema: a missing required key,
    a value of another type, an array of another length, a number that is not finite."""
    errors: list[str] = []
    if not isinstance(message, dict):
        return [f"{where}: not an object"]
    for key in schema.get("required", []):
        if key not in message:
            errors.append(f"{where}.{key}: missing")
    for key, field in schema.get("properties", {}).items():
        if key in message:
            errors += _value_errors(message[key], field, f"{where}.{key}")
    return errors


def _value_errors(value: Any, field: dict[str, Any], where: str) -> list[str]:
    if isinstance(field.get("oneOf"), list):
        allowed = {alt["const"] for alt in field["oneOf"]}
        return [] if value in allowed else [f"{where}: {value!r} is none of {sorted(allowed)}"]
    kind = field.get("type")
    if kind == "object":
        return message_errors(value, field, where)
    if kind == "array":
        if not isinstance(value, list):
            return [f"{where}: not an array"]
        errors = []
        if len(value) < field.get("minItems", 0) or len(value) > field.get("maxItems", len(value)):
            errors.append(f"{where}: {len(value)} items, outside minItems/maxItems")
        for i, item in enumerate(value):
            errors += _value_errors(item, field["items"], f"{where}[{i}]")
        return errors
    checks = {
        "boolean": lambda v: isinstance(v, bool),
        "string": lambda v: isinstance(v, str),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: (
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        ),
    }
    check = checks.get(str(kind))
    if check is None or not check(value):
        return [f"{where}: {value!r} is not {kind}"]
    return []
