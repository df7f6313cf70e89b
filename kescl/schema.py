"""JSON documents checked against their schema, with one sentence per problem.

Model files, capture headers and capture journals are JSON; their schemas
(built next to each reader from the specs in formats/) are checked with
``jsonschema`` before any field is used, so a list where a name belongs, a
number given as a string or a boolean, or a missing key is refused naming
the file and the field instead of failing later with a TypeError.
"""

from __future__ import annotations

import json

from kescl.errors import KesclError

NUMBER = {"type": "number"}          # jsonschema's number excludes booleans, as JSON's does
NONNEG = {"type": "number", "minimum": 0}
STRING = {"type": "string"}


def numbers(n: int | None = None, item=NUMBER) -> dict:
    """An array of ``n`` numbers (any length if None)."""
    s = {"type": "array", "items": item}
    if n is not None:
        s.update(minItems=n, maxItems=n)
    return s


def parse_json(text: str, where: str, what: str = "JSON"):
    """json.loads with errors (syntax, nesting too deep) as sentences naming ``where``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise KesclError(f"{where}: not valid {what} (line {exc.lineno}: {exc.msg}).") from None
    except RecursionError:                # e.g. 100,000 nested '[': the parser's recursion limit
        raise KesclError(f"{where}: the {what} nests too deeply to be a kescl file.") from None


def field_path(error) -> str:
    """'params.alpha_x' / 'plan.poses[3][1]' for a jsonschema error's location."""
    out = ""
    for part in error.absolute_path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


_validators: dict[int, object] = {}


def validate(doc, schema: dict, where: str, what: str = "", end: str = "") -> None:
    """Refuse ``doc`` unless it matches ``schema``: one sentence naming ``where`` and the field.

    ``end`` is appended to the sentence (what to do about it).
    """
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import best_match

    validator = _validators.get(id(schema))
    if validator is None or validator.schema is not schema:
        validator = _validators[id(schema)] = Draft202012Validator(schema)
    if validator.is_valid(doc):
        return
    error = best_match(validator.iter_errors(doc))
    if error is None:
        return
    field = field_path(error)
    at = f"field '{field}'" if field else (what or "the document")
    raise KesclError(f"{where}: {at}: {_say(error)}{end}.")


def _say(error) -> str:
    """A short reason in words (jsonschema's own messages quote the whole value)."""
    v, kind = error.validator, error.validator_value
    value = error.instance
    shown = json.dumps(value, default=repr) if not isinstance(value, (dict, list)) else type(value).__name__.replace(
        "dict", "an object").replace("list", "a list")
    if v == "type":
        kinds = kind if isinstance(kind, list) else [kind]
        return f"must be {' or '.join(_KIND.get(k, k) for k in kinds)}, not {shown}"
    if v == "required":
        return error.message.replace("is a required property", "is missing")
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        words = {"minimum": "at least", "maximum": "at most", "exclusiveMinimum": "more than",
                 "exclusiveMaximum": "less than"}
        return f"must be {words[v]} {kind:g}, not {shown}"
    if v in ("minItems", "maxItems"):
        return f"must hold {'at least' if v == 'minItems' else 'at most'} {kind} item(s), not {len(value)}"
    if v == "enum":
        return f"must be one of {', '.join(json.dumps(k) for k in kind)}, not {shown}"
    if v == "const":
        return f"must be {json.dumps(kind)}, not {shown}"
    if v == "additionalProperties":
        return error.message.replace("Additional properties are not allowed", "unknown key(s)")
    if v == "maxLength":
        return f"is longer than {kind} characters"
    return error.message


_KIND = {"number": "a number", "integer": "an integer", "string": "a string", "object": "an object",
         "array": "a list", "boolean": "true or false", "null": "null"}
