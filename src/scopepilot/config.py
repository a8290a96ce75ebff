"""The base of every configuration model: finite numbers, no silent type coercion, units on every number.

Scenario and setup files are data a user types; three mistakes used to pass silently
and they are refused here, for every model at once:

- NaN or infinite numbers (``allow_inf_nan=False``): an infinite ``rcm_alarm`` disables the
  alarm, a NaN amplitude drops an instrument out;
- a boolean where a number is meant (``duration: true`` read as 1 s);
- a number without a unit: every float field is annotated with one of the unit types
  below (:data:`Meters`, :data:`MetersPerSecond`, …). ``units: mm`` scales exactly the
  fields marked as lengths or linear speeds (:func:`scale_lengths`), so a new length field
  cannot be forgotten by a hand-kept list, and a test checks that no float field lacks a unit.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Callable, Union

from pydantic import BaseModel, ConfigDict, model_validator


@dataclass(frozen=True)
class Unit:
    """The unit of a number in a configuration file; ``metric_length`` ones scale with ``units: mm``."""

    symbol: str
    metric_length: bool = False


METRE = Unit("m", metric_length=True)
METRE_PER_SECOND = Unit("m/s", metric_length=True)

Meters = Annotated[float, METRE]
MetersPerSecond = Annotated[float, METRE_PER_SECOND]
Seconds = Annotated[float, Unit("s")]
Hertz = Annotated[float, Unit("1/s")]
Radians = Annotated[float, Unit("rad")]
RadiansPerSecond = Annotated[float, Unit("rad/s")]
Degrees = Annotated[float, Unit("deg")]
Pixels = Annotated[float, Unit("px")]
Ratio = Annotated[float, Unit("1")]
Point3 = tuple[Meters, Meters, Meters]


def _allows_bool(annotation: Any) -> bool:
    if annotation is bool or annotation is Any:
        return True
    return any(_allows_bool(a) for a in typing.get_args(annotation))


def _holds_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


class ConfigModel(BaseModel):
    """Frozen, unknown keys refused, numbers finite, no bool for a number (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_bool_for_number(cls, data):
        # a model validator, not a field one: pydantic forbids 'before' validators on union discriminators
        if isinstance(data, dict):
            for name, value in data.items():
                field = cls.model_fields.get(name)
                if field is not None and _holds_bool(value) and not _allows_bool(field.annotation):
                    raise ValueError(f"{name}: must be a number, not the boolean {str(value).lower()}")
        return data


# ---------------------------------------------------------------- units of the fields
def _units_in(annotation: Any, metadata: list | tuple = ()) -> list[Unit]:
    found = [m for m in metadata if isinstance(m, Unit)]
    if typing.get_origin(annotation) is Annotated:
        found += [m for m in annotation.__metadata__ if isinstance(m, Unit)]
    return found


def _members(annotation: Any) -> list[Any]:
    """The alternatives of a Union / Optional (the annotation itself otherwise); an Annotated member is kept."""
    if typing.get_origin(annotation) is Annotated and typing.get_origin(typing.get_args(annotation)[0]) in (
            Union, types.UnionType):
        annotation = typing.get_args(annotation)[0]
    if typing.get_origin(annotation) in (Union, types.UnionType):
        out = []
        for a in typing.get_args(annotation):
            out += _members(a)
        return out
    return [annotation]


def _bare(annotation: Any) -> Any:
    return typing.get_args(annotation)[0] if typing.get_origin(annotation) is Annotated else annotation


def _model_for(annotation: Any, data: Any) -> type[BaseModel] | None:
    """The model class a mapping ``data`` validates as (discriminated unions chosen by their ``kind``)."""
    models = [m for m in map(_bare, _members(annotation)) if isinstance(m, type) and issubclass(m, BaseModel)]
    if not models or not isinstance(data, dict):
        return None
    if len(models) == 1:
        return models[0]
    for m in models:
        kind = m.model_fields.get("kind")
        if kind is not None and data.get("kind", kind.default) == kind.default:
            return m
    return None


def _scale_value(annotation: Any, metadata, value: Any, factor: float,
                 resolve: Callable[[str, str], type[BaseModel] | None]) -> Any:
    if value is None or isinstance(value, bool):
        return value
    units = _units_in(annotation, metadata)
    for member in _members(annotation):
        units = units or _units_in(member)
    if units:
        if units[0].metric_length and isinstance(value, (int, float)):
            return value * factor
        return value
    for member in map(_bare, _members(annotation)):
        origin = typing.get_origin(member)
        args = typing.get_args(member)
        if origin is tuple and isinstance(value, (list, tuple)) and args and args[-1] is not Ellipsis:
            if len(value) == len(args):
                return [_scale_value(a, (), v, factor, resolve) for a, v in zip(args, value)]
        if origin is list and isinstance(value, list) and args:
            return [_scale_value(args[0], (), v, factor, resolve) for v in value]
    model = _model_for(annotation, value)
    if model is not None:
        return scale_lengths(model, value, factor, resolve)
    return value


def scale_lengths(model: type[BaseModel], data: dict, factor: float,
                  resolve: Callable[[str, str], type[BaseModel] | None] | None = None) -> dict:
    """A copy of ``data`` (the mapping that validates as ``model``) with every length and linear speed × ``factor``.

    ``resolve(field, key)`` names the model of ``data[field][key]`` for free-form mappings
    (a scenario's ``alternatives.aehr`` is an :class:`AehrParams`).
    """
    resolve = resolve or (lambda field, key: None)
    out = dict(data)
    for name, field in model.model_fields.items():
        if name not in out:
            continue
        value = out[name]
        if isinstance(value, dict) and typing.get_origin(field.annotation) is dict:
            out[name] = {k: (scale_lengths(sub, v, factor, resolve) if (sub := resolve(name, k)) and isinstance(v, dict)
                             else v) for k, v in value.items()}
            continue
        out[name] = _scale_value(field.annotation, field.metadata, value, factor, resolve)
    return out


def mapping_in_si(model: type[BaseModel], raw: dict,
                  resolve: Callable[[str, str], type[BaseModel] | None] | None = None) -> dict:
    """A file's mapping in SI units: with ``units: mm`` every length and linear speed of ``model`` × 1e-3.

    Raises ``ValueError("units: ...")`` for a unit other than ``m`` or ``mm``; the result has ``units: m``.
    """
    units = raw.get("units", "m")
    if units not in ("m", "mm"):
        raise ValueError(f"units: must be 'm' or 'mm', got {units!r}")
    out = scale_lengths(model, raw, 1e-3, resolve) if units == "mm" else dict(raw)
    out["units"] = "m"
    return out


def unitless_float_fields(model: type[BaseModel], prefix: str = "",
                          resolve_models: Callable[[str], list[type[BaseModel]]] | None = None,
                          seen: set | None = None) -> list[str]:
    """Dotted names of the float fields of ``model`` (recursively) that carry no :class:`Unit`."""
    seen = set() if seen is None else seen
    if model in seen:
        return []
    seen.add(model)
    missing = []
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        missing += _unitless(field.annotation, field.metadata, path, seen)
        if resolve_models is not None:
            for sub in resolve_models(name):
                missing += unitless_float_fields(sub, f"{path}.{sub.__name__}.", resolve_models, seen)
    return missing


def _unitless(annotation, metadata, path: str, seen: set) -> list[str]:
    if _units_in(annotation, metadata):
        return []
    out = []
    for member in _members(annotation):
        if _units_in(member):
            continue
        member = _bare(member)
        if member is float:
            out.append(path)
        elif isinstance(member, type) and issubclass(member, BaseModel):
            out += unitless_float_fields(member, f"{path}.", None, seen)
        elif typing.get_origin(member) in (tuple, list):
            for i, a in enumerate(typing.get_args(member)):
                if a is not Ellipsis:
                    out += _unitless(a, (), f"{path}[{i}]", seen)
    return out


__all__ = ["ConfigModel", "Unit", "Meters", "MetersPerSecond", "Seconds", "Hertz", "Radians", "RadiansPerSecond",
           "Degrees", "Pixels", "Ratio", "Point3", "mapping_in_si", "scale_lengths", "unitless_float_fields"]
