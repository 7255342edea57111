"""The setups of a sweep: a TOML file of named setups and/or a grid, each a preset plus overrides.

Every setup is validated as a whole before anything is driven, so a bad value fails at once as a
`ConfigError` naming the setup and the field (format in `load_setups`).
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from promod.errors import ConfigError
from promod.vehicle import Setup, VehicleParams, load_preset

__all__ = ["SetupSpec", "SweepSetups", "effective_value", "load_setups", "setup_params"]

_SETUP_FIELDS = frozenset(Setup.model_fields)


class _Named(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.=,+\-]+$")
    base: str | None = None
    parameters: dict[str, float] = Field(default_factory=dict)


class _File(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    base: str = "av21"
    setups: list[_Named] = Field(default_factory=list)
    grid: dict[str, list[float]] = Field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SetupSpec:
    """One setup: its name, base preset and parameter values (JSON-ready)."""

    name: str
    base: str
    parameters: dict[str, float]


@dataclass(frozen=True, slots=True)
class SweepSetups:
    """The setups of a file in order, and the parameters that vary across them (the plots' axes)."""

    setups: tuple[SetupSpec, ...]
    swept: tuple[str, ...]


def setup_params(spec: SetupSpec) -> VehicleParams:
    """The vehicle parameters of a setup: base preset, dotted overrides, then `Setup` fields."""
    params = load_preset(spec.base)
    data = params.model_dump()
    setup: dict[str, float] = {}
    for key, value in spec.parameters.items():
        if key in _SETUP_FIELDS:
            setup[key] = value
            continue
        section, _, field = key.partition(".")
        if not field or not isinstance(data.get(section), dict) or field not in data[section]:
            raise ConfigError(
                f"setup {spec.name!r}: unknown parameter {key!r}; use a Setup field "
                f"({', '.join(sorted(_SETUP_FIELDS))}) or a preset path like 'aero.cda'"
            )
        data[section][field] = value
    try:
        params = VehicleParams.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(f"setup {spec.name!r}: {'.'.join(map(str, err['loc']))}: {err['msg']}") from None
    try:
        return params.with_setup(setup or None)
    except ConfigError as exc:
        raise ConfigError(f"setup {spec.name!r}: {exc}") from None


def effective_value(spec: SetupSpec, name: str) -> float | None:
    """The value parameter `name` has in setup `spec`: its own, else the base preset's (a scale's
    is 1.0), so that a setup leaving a swept parameter alone still has its place on that axis."""
    if name in spec.parameters:
        return float(spec.parameters[name])
    if name in _SETUP_FIELDS:
        default = Setup.model_fields[name].default
        if default is not None:
            return float(default)
        p = load_preset(spec.base)
        if name == "brake_bias":
            return float(p.brakes.bias_front)
        if name == "mass":
            return float(p.chassis.mass)
        if name == "aero_balance":
            return float(p.aero.cla_front / (p.aero.cla_front + p.aero.cla_rear))
        return None
    section, _, field = name.partition(".")
    value = load_preset(spec.base).model_dump().get(section, {}).get(field)
    return float(value) if isinstance(value, int | float) else None


def _fmt(v: float) -> str:
    return f"{v:g}"


def load_setups(path: str | Path) -> SweepSetups:
    """Read a setups file; every setup validated (`ConfigError`: file, setup, field).

    The file, for example::

        base = "av21"                       # the preset every setup starts from
        [[setups]]
        name = "baseline"                   # no parameters: the preset as it is
        [[setups]]
        name = "low-drag"
        parameters = { downforce_scale = 0.85, "aero.cda" = 0.80 }
        [grid]                              # every combination is a setup
        downforce_scale = [0.9, 1.0, 1.1]
        brake_bias = [0.52, 0.56]

    A parameter is a `vehicle.Setup` field (brake_bias, aero_balance, downforce_scale, grip_scale,
    power_scale, mass) or a dotted `VehicleParams` path ("aero.cda", "tire.lambda_mu_lat"). Each
    setup is re-validated as a whole (`model_validate`), so a bad value is a `ConfigError` naming the
    setup and the field, before anything is driven.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"setups file {p}: no such file")
    try:
        raw: Any = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"setups file {p}: invalid TOML: {exc}") from None
    try:
        spec = _File.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(f"setups file {p}: {'.'.join(map(str, err['loc'])) or '(top level)'}: {err['msg']}") from None
    out = [SetupSpec(s.name, s.base or spec.base, dict(s.parameters)) for s in spec.setups]
    if spec.grid:
        keys = list(spec.grid)
        for key in keys:
            if not spec.grid[key]:
                raise ConfigError(f"setups file {p}: grid.{key} has no values")
        for combo in itertools.product(*(spec.grid[k] for k in keys)):
            name = ",".join(f"{k}={_fmt(v)}" for k, v in zip(keys, combo, strict=True))
            out.append(SetupSpec(name, spec.base, dict(zip(keys, map(float, combo), strict=True))))
    if not out:
        raise ConfigError(f"setups file {p}: no [[setups]] and no [grid]: nothing to sweep")
    names = [s.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"setups file {p}: setup names repeat: {dup}")
    for s in out:
        setup_params(s)  # validate every setup before driving any
    keys = list(dict.fromkeys(k for s in out for k in s.parameters))
    swept = tuple(k for k in keys if len({s.parameters.get(k) for s in out}) > 1)
    return SweepSetups(tuple(out), swept)
