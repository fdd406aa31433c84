"""The ``gprl-front/1`` codec: a Pareto front (and a single policy) to and from JSON text.

The format is documented in ``docs/front-format.md``. This module only translates: it turns
metadata and ``(complexity, model_return, Policy)`` rows into text and back, validating
everything on the way in and out. Expressions are parsed by the front-format grammar
(:mod:`gprl.expressions`), never evaluated; every error names the file, the key or the
entry (``entries[2].expressions[0]``) and the problem. The value type and file I/O live in
:mod:`gprl.front`.

In memory the metadata use gprl's names; the file keeps the format's keys:
``division_epsilon`` is ``protected_division_epsilon`` and ``fitness_info`` is ``fitness``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from gprl.expressions import is_valid_variable_name, lagged_variable_names, parse_expression
from gprl.limits import LIMITS, limit
from gprl.policy import Normalization, Policy
from gprl.versions import check_format_tag

__all__ = ["FORMAT", "POLICY_FORMAT", "decode_front", "decode_policy", "encode_front", "encode_policy"]

FORMAT = "gprl-front/1"
POLICY_FORMAT = "gprl-policy/1"
_HEADER_KEYS = (
    "benchmark", "variables", "actions", "action_low", "action_high", "history",
    "normalization", "protected_division_epsilon",
)
_FRONT_KEYS = ("format", *_HEADER_KEYS, "complexity_weights", "fitness", "entries")
_POLICY_KEYS = ("format", *_HEADER_KEYS, "expressions")

#: complexity, fitness, policy, and the returns on each member of an ensemble model (or None)
Row = tuple[float, float, Policy, "tuple[float, ...] | None"]
MAX_MEMBER_RETURNS = 256  # an entry's member_returns may hold no more (docs/front-format.md)


class _Errors:
    """Raises ValueError/TypeError messages that start with the source and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, problem: str, error: type[Exception] = ValueError) -> None:
        raise error(f"{self.source}: {key} {problem}.")


# --------------------------------------------------------------------------- writing


def encode_front(metadata: Mapping[str, Any], rows: Iterable[Row]) -> str:
    """The ``front.json`` text of a front: its metadata and rows sorted by complexity.

    Raises:
        ValueError: inconsistent metadata, a policy that does not match it, an expression
            outside the grammar or a non-finite number (JSON has no inf/nan).
    """
    document = _header_document(metadata, "save_front")
    document["format"] = FORMAT
    document["complexity_weights"] = dict(metadata["complexity_weights"])
    document["fitness"] = dict(metadata.get("fitness_info") or {})
    errors = _Errors("save_front")
    _check_weights_and_fitness(document, errors)
    try:
        json.dumps(document["fitness"], allow_nan=False)
    except (TypeError, ValueError) as error:
        errors.fail("fitness", f"must be JSON-serialisable ({error})")
    names = lagged_variable_names(document["variables"], document["history"])
    entries = [_entry_row(index, row, document, names) for index, row in enumerate(rows)]
    entries.sort(key=lambda entry: entry["complexity"])
    document["entries"] = entries
    return _layout({key: document[key] for key in _FRONT_KEYS})


def encode_policy(policy: Policy, benchmark: str | None = None) -> str:
    """The ``gprl-policy/1`` text of one policy: the front header and its expressions."""
    metadata = {
        "benchmark": benchmark, "variables": policy.base_variable_names,
        "actions": policy.action_names, "action_low": policy.action_low,
        "action_high": policy.action_high, "history": policy.history,
        "normalization": policy.normalization, "division_epsilon": policy.division_epsilon,
    }
    document = _header_document(metadata, "Policy.save")
    document["format"] = POLICY_FORMAT
    document["expressions"] = list(policy.expression_strings)
    return _layout({key: document[key] for key in _POLICY_KEYS})


def _header_document(metadata: Mapping[str, Any], source: str) -> dict[str, Any]:
    normalization = metadata.get("normalization")
    document = {
        "benchmark": metadata.get("benchmark"),
        "variables": _plain_names(metadata["variables"]),
        "actions": _plain_names(metadata["actions"]),
        "action_low": _plain_numbers(metadata["action_low"]),
        "action_high": _plain_numbers(metadata["action_high"]),
        "history": metadata.get("history", 0),
        "normalization": normalization.to_dict() if isinstance(normalization, Normalization) else normalization,
        "protected_division_epsilon": metadata["division_epsilon"],
    }
    _check_header(document, _Errors(source))
    document["protected_division_epsilon"] = float(document["protected_division_epsilon"])
    return document


def _plain_names(values: Any) -> Any:
    return values if isinstance(values, str) else list(values)


def _plain_numbers(values: Any) -> Any:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        return values
    return [float(v) if hasattr(v, "__float__") and not isinstance(v, bool) else v for v in values]


def _layout(document: Mapping[str, Any]) -> str:
    """JSON with one line per top-level key and per entry, as in the format's example."""
    def dump(value: Any) -> str:
        return json.dumps(value, ensure_ascii=False, allow_nan=False)

    lines = [f"  {dump(key)}: {dump(value)}," for key, value in document.items() if key != "entries"]
    if "entries" not in document:
        lines[-1] = lines[-1].rstrip(",")
        return "{\n" + "\n".join(lines) + "\n}\n"
    entries = [f"    {dump(entry)}" for entry in document["entries"]]
    body = "[]" if not entries else "[\n" + ",\n".join(entries) + "\n  ]"
    return "{\n" + "\n".join(lines) + f'\n  "entries": {body}\n}}\n'


def _entry_row(index: int, row: Row, document: Mapping[str, Any], names: Sequence[str]) -> dict[str, Any]:
    where = f"save_front: entries[{index}]"
    complexity, model_return, policy, member_returns = row
    for label, value in (("complexity", complexity), ("model_return", model_return)):
        if isinstance(value, bool) or not hasattr(value, "__float__"):
            raise TypeError(f"{where}: {label} must be a number, got {value!r}.")
        if not math.isfinite(float(value)):
            raise ValueError(f"{where}: {label} is {value!r}; JSON has no inf or nan, so drop "
                             "the entry or give it a finite value.")
    if not isinstance(policy, Policy):
        raise TypeError(f"{where}: expected a Policy, got {type(policy).__name__}.")
    _check_policy_matches(policy, document, names, where)
    try:
        expressions = list(policy.expression_strings)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None
    for position, text in enumerate(expressions):
        try:
            parse_expression(text, names, division_epsilon=document["protected_division_epsilon"])
        except ValueError as error:
            raise ValueError(f"{where}.expressions[{position}]: {error}") from None
    complexity = float(complexity)
    entry = {
        "complexity": int(complexity) if complexity.is_integer() else complexity,
        "fitness": float(model_return),
        "expressions": expressions,
    }
    if member_returns is not None:
        values = [float(value) for value in member_returns]
        if not 1 <= len(values) <= MAX_MEMBER_RETURNS or not all(math.isfinite(value) for value in values):
            raise ValueError(f"{where}: member_returns must be 1 to {MAX_MEMBER_RETURNS} finite numbers, "
                             f"got {values[:8]}.")
        entry["member_returns"] = values
    return entry


def _check_policy_matches(policy: Policy, document: Mapping[str, Any], names: Sequence[str], where: str) -> None:
    problems = []
    if tuple(policy.variable_names) != tuple(names):
        problems.append(f"inputs {list(policy.variable_names)[:6]} vs {list(names)[:6]}")
    if len(policy.expressions) != len(document["actions"]):
        problems.append(f"{len(policy.expressions)} expressions for {len(document['actions'])} actions")
    if list(policy.action_low) != document["action_low"] or list(policy.action_high) != document["action_high"]:
        problems.append(f"bounds {policy.action_low}..{policy.action_high} vs "
                        f"{document['action_low']}..{document['action_high']}")
    if policy.division_epsilon != document["protected_division_epsilon"]:
        problems.append(f"division epsilon {policy.division_epsilon} vs {document['protected_division_epsilon']}")
    normalization = policy.normalization.to_dict() if policy.normalization else None
    if normalization != document["normalization"]:
        problems.append("normalization")
    if problems:
        raise ValueError(f"{where}: the policy does not match the front's metadata: {'; '.join(problems)}.")


# --------------------------------------------------------------------------- reading


def decode_front(text: str, source: str) -> tuple[dict[str, Any], list[Row]]:
    """Metadata and rows of a ``front.json`` text; ``source`` names it in error messages.

    Raises:
        ValueError: not JSON, a wrong format tag, a missing or ill-typed key, or an invalid
            entry; the message names the key or ``entries[i]`` and the problem.
    """
    document = _decoded(text, source, FORMAT, _FRONT_KEYS)
    errors = _Errors(source)
    _check_header(document, errors)
    _check_weights_and_fitness(document, errors)
    if not isinstance(document["entries"], list):
        errors.fail("entries", f"must be a list, got {type(document['entries']).__name__}")
    _check_size("entries", len(document["entries"]), "entries", errors)
    metadata = _metadata(document)
    metadata["complexity_weights"] = dict(document["complexity_weights"])
    metadata["fitness_info"] = dict(document["fitness"])
    rows = [_read_entry(index, entry, metadata, errors) for index, entry in enumerate(document["entries"])]
    rows.sort(key=lambda row: row[0])
    return metadata, rows


def decode_policy(text: str, source: str) -> tuple[Policy, str | None]:
    """The policy of a ``gprl-policy/1`` text and the benchmark it names (never resolved)."""
    document = _decoded(text, source, POLICY_FORMAT, _POLICY_KEYS)
    errors = _Errors(source)
    _check_header(document, errors)
    metadata = _metadata(document)
    return _policy(document["expressions"], metadata, "expressions", errors), metadata["benchmark"]


def _decoded(text: str, source: str, expected: str, required: Sequence[str]) -> dict[str, Any]:
    try:
        document = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_reject_duplicates)
    except json.JSONDecodeError as error:
        raise ValueError(f"{source} is not valid JSON: {error.msg} at line {error.lineno}, "
                         f"column {error.colno}.") from None
    except ValueError as error:
        raise ValueError(f"{source} is not valid: {error}.") from None
    if not isinstance(document, dict):
        raise ValueError(f"{source}: must hold a JSON object, got {type(document).__name__}.")
    check_format_tag(document.get("format"), expected, source)
    missing = [key for key in required if key not in document]
    if missing:
        raise ValueError(f"{source}: lacks required keys {', '.join(missing)}.")
    return document


def _metadata(document: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "benchmark": document["benchmark"],
        "variables": tuple(document["variables"]),
        "actions": tuple(document["actions"]),
        "action_low": tuple(float(v) for v in document["action_low"]),
        "action_high": tuple(float(v) for v in document["action_high"]),
        "history": document["history"],
        "normalization": None if document["normalization"] is None else Normalization.from_dict(document["normalization"]),
        "division_epsilon": float(document["protected_division_epsilon"]),
    }


def _read_entry(index: int, entry: Any, metadata: Mapping[str, Any], errors: _Errors) -> Row:
    key = f"entries[{index}]"
    if not isinstance(entry, dict):
        errors.fail(key, f"must be an object with complexity, fitness and expressions, got {type(entry).__name__}")
    missing = [k for k in ("complexity", "fitness", "expressions") if k not in entry]
    if missing:
        errors.fail(key, f"lacks {', '.join(missing)}")
    for part in ("complexity", "fitness"):
        if not _is_number(entry[part]):
            errors.fail(f"{key}.{part}", f"must be a finite number, got {str(entry[part])[:40]!r}")
    policy = _policy(entry["expressions"], metadata, f"{key}.expressions", errors)
    return entry["complexity"], float(entry["fitness"]), policy, _member_returns(entry, key, errors)


def _member_returns(entry: dict[str, Any], key: str, errors: _Errors) -> tuple[float, ...] | None:
    """The optional ``member_returns``: 1 to MAX_MEMBER_RETURNS finite numbers, checked before use."""
    if "member_returns" not in entry:
        return None
    values = entry["member_returns"]
    if not isinstance(values, list) or not 1 <= len(values) <= MAX_MEMBER_RETURNS:
        size = len(values) if isinstance(values, list) else type(values).__name__
        errors.fail(f"{key}.member_returns", f"must be a list of 1 to {MAX_MEMBER_RETURNS} numbers, got {size}")
    bad = next((position for position, value in enumerate(values) if not _is_number(value)), None)
    if bad is not None:
        errors.fail(f"{key}.member_returns[{bad}]", f"must be a finite number, got {str(values[bad])[:40]!r}")
    return tuple(float(value) for value in values)


def _policy(expressions: Any, metadata: Mapping[str, Any], key: str, errors: _Errors) -> Policy:
    actions = metadata["actions"]
    if not isinstance(expressions, list) or len(expressions) != len(actions) or \
            not all(isinstance(text, str) for text in expressions):
        errors.fail(key, f"must be a list of {len(actions)} strings (one per action: "
                    f"{', '.join(actions)}), got {str(expressions)[:80]}")
    names = lagged_variable_names(metadata["variables"], metadata["history"])
    parsed = []
    for position, text in enumerate(expressions):
        try:
            parsed.append(parse_expression(text, names, division_epsilon=metadata["division_epsilon"]))
        except ValueError as error:
            errors.fail(f"{key}[{position}]", f"is invalid: {error}".rstrip("."))
    return Policy(
        tuple(parsed), tuple(names), metadata["action_low"], metadata["action_high"],
        normalization=metadata["normalization"], history=metadata["history"],
        division_epsilon=metadata["division_epsilon"], action_names=actions,
    )


# --------------------------------------------------------------------------- validation


def _is_number(value: Any) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond float's range (JSON allows any length)
        return False


def _check_size(key: str, size: int, name: str, errors: _Errors) -> None:
    """Refuse a size above the limit ``name`` of :mod:`gprl.limits` before it is used."""
    bound, variable = limit(name)
    if size > bound:
        errors.fail(key, f"asks for {size:,} {LIMITS[name][2]}, more than the limit of {bound:,} "
                    f"(raise it with {variable}=N)")


def _check_names(document: Mapping[str, Any], key: str, errors: _Errors) -> None:
    names = document[key]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        errors.fail(key, f"must be a non-empty list of names, got {str(names)[:80]}")
    seen: set[str] = set()
    duplicates = sorted({name for name in names if name in seen or seen.add(name)})
    if duplicates:
        errors.fail(key, f"has duplicates {duplicates[:6]}")
    if key == "variables":
        invalid = [name for name in names if not is_valid_variable_name(name)]
        if invalid:
            errors.fail(key, f"has names {invalid[:6]} that expressions cannot use (identifiers "
                        "other than and, or, True, False, tanh, abs, if and Python keywords)")


def _check_header(document: Mapping[str, Any], errors: _Errors) -> None:
    if document["benchmark"] is not None and not isinstance(document["benchmark"], str):
        errors.fail("benchmark", f"must be a string or null, got {str(document['benchmark'])[:40]!r}")
    for key, name in (("variables", "variables"), ("actions", "actions")):
        if isinstance(document[key], list):
            _check_size(key, len(document[key]), name, errors)
    _check_names(document, "variables", errors)
    _check_names(document, "actions", errors)
    n_actions = len(document["actions"])
    for key in ("action_low", "action_high"):
        bounds = document[key]
        if not isinstance(bounds, list) or len(bounds) != n_actions or not all(_is_number(v) for v in bounds):
            errors.fail(key, f"must be a list of {n_actions} finite numbers (one per action), got {str(bounds)[:80]}")
    if any(low > high for low, high in zip(document["action_low"], document["action_high"])):
        errors.fail("action_low", f"must be <= action_high, got {document['action_low']} and {document['action_high']}")
    history = document["history"]
    if isinstance(history, bool) or not isinstance(history, int) or history < 0:
        errors.fail("history", f"must be an integer >= 0, got {str(history)[:40]!r}")
    _check_size("history", history, "history", errors)
    _check_size("history", len(document["variables"]) * max(history, 1), "inputs", errors)
    _check_normalization(document["normalization"], document["variables"], errors)
    epsilon = document["protected_division_epsilon"]
    if not _is_number(epsilon) or epsilon < 0:
        errors.fail("protected_division_epsilon", f"must be a number >= 0, got {str(epsilon)[:40]!r}")


def _check_weights_and_fitness(document: Mapping[str, Any], errors: _Errors) -> None:
    weights = document["complexity_weights"]
    if not isinstance(weights, dict) or not all(isinstance(k, str) and _is_number(v) for k, v in weights.items()):
        errors.fail("complexity_weights", f"must be an object of name: number, got {str(weights)[:80]}")
    if not isinstance(document["fitness"], dict):
        errors.fail("fitness", f"must be an object, got {str(document['fitness'])[:80]}")


def _check_normalization(normalization: Any, variables: list[str], errors: _Errors) -> None:
    if normalization is None:
        return
    if not isinstance(normalization, dict) or set(normalization) != {"mean", "std"}:
        errors.fail("normalization", "must be null or {\"mean\": {name: value}, \"std\": "
                    f"{{name: value}}}}, got {str(normalization)[:80]}")
    for part in ("mean", "std"):
        values = normalization[part]
        if not isinstance(values, dict) or set(values) != set(variables):
            found = sorted(values)[:6] if isinstance(values, dict) else str(values)[:40]
            errors.fail(f"normalization.{part}", f"must have one value per variable "
                        f"({', '.join(variables[:6])}), got {found!r}")
        for name, value in values.items():
            if not _is_number(value) or (part == "std" and value <= 0):
                errors.fail(f"normalization.{part}.{name}",
                            f"must be a finite number{' > 0' if part == 'std' else ''}, got {value!r}")


def _reject_constant(text: str) -> None:
    raise ValueError(f"non-finite number {text} (JSON has no inf or nan)")


def _reject_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise ValueError(f"duplicate key {key[:40]!r}")
        result[key] = value
    return result
