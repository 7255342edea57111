"""Personas of the reference drivers: a professional's style as data.

A `Persona` holds what makes one virtual professional differ from another (line, share of the
envelope, delays, motor noise, lap-to-lap variation); `PERSONAS` ships three and `load_persona`
reads more from TOML. Targets are relative to the car's own envelope, so a persona drives any
setup without retuning.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from promod._io import read_toml, validate_model
from promod.errors import ConfigError

__all__ = ["PERSONAS", "Persona", "get_persona", "load_persona", "persona_names"]


class Persona(BaseModel):
    """One virtual professional's driving style (all lengths m, times s, shares of 1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, description="registry key")
    description: str = Field("", description="one line on the style")
    # -- line
    shortest_path_blend: float = Field(
        0.0,
        ge=0,
        le=1,
        description="share of the shortest path (elastic band, pure contraction) blended into the "
        "minimum-curvature line [-]; 0: minimum curvature",
    )
    apex_shift: float = Field(
        0.0,
        ge=-15,
        le=15,
        description="the line's corner shape moved along s at every corner [m]; > 0: late apex",
    )
    line_margin: float = Field(0.75, ge=0.3, le=2.0, description="clearance of the line to the edges [m]")
    # -- use of the envelope
    grip_use: float = Field(0.97, gt=0.8, le=1.0, description="share of the lateral limit used [-]")
    brake_use: float = Field(0.97, gt=0.8, le=1.0, description="share of the braking limit used [-]")
    trail_braking: float = Field(
        0.3,
        ge=0,
        le=1,
        description="braking while turning: combined exponent 1 + trail_braking·(p_env − 1) of "
        "the braking pass [-]; 0: brake only in a straight line, 1: the envelope's own shape",
    )
    throttle_exponent: float = Field(
        1.0,
        ge=0,
        le=1,
        description="throttle while turning, as trail_braking for the accelerating pass [-]",
    )
    throttle_rate: float = Field(4.0, gt=0, description="fastest throttle application [1/s]")
    brake_release_rate: float = Field(6.0, gt=0, description="fastest brake release [1/s]")
    # -- perception and control
    near_time: float = Field(0.3, gt=0, description="near-point preview T_near·v [s]")
    near_min: float = Field(12.0, gt=0, description="shortest near-point distance [m]")
    far_time: float = Field(0.1, ge=0, description="far point: curvature anticipation ahead [s]")
    predict_time: float = Field(0.3, ge=0, description="horizon the errors are predicted over [s]")
    yaw_time: float = Field(0.1, gt=0, le=1, description="internal model: time constant of the car's yaw response [s]")
    damping: float = Field(1.5, gt=0, description="damping ratio ζ of the near-point loop [-]")
    yaw_gain: float = Field(0.3, ge=0, description="yaw-rate (vestibular) damping loop gain [-]")
    integral_gain: float = Field(0.3, ge=0, description="weight of the lateral-error integral [-]")
    speed_preview: float = Field(0.3, gt=0, description="speed target read this far ahead [s]")
    # -- human motor system
    reaction_delay: float = Field(0.08, ge=0, le=0.3, description="sensory-motor dead time [s]")
    neuromuscular_lag: float = Field(0.06, gt=0, le=0.3, description="first-order lag of the limbs [s]")
    steer_noise: float = Field(0.01, ge=0, le=0.2, description="motor noise std per unit steering-wheel angle [-]")
    steer_noise_floor: float = Field(
        0.0003, ge=0, le=0.01, description="motor noise std at zero steer, at the road wheel [rad]"
    )
    pedal_noise: float = Field(0.02, ge=0, le=0.3, description="motor noise std per unit pedal [-]")
    noise_time: float = Field(0.15, gt=0, description="correlation time of the motor noise [s]")
    # -- lap-to-lap variation (drawn per corner and lap)
    brake_point_std: float = Field(
        3.0,
        ge=0,
        le=20,
        description="brake-point shift std [m]; later than the persona's own only as far as the "
        "braking envelope has room left (1/brake_use)",
    )
    throttle_point_std: float = Field(3.0, ge=0, le=20, description="throttle-point shift std [m]")
    apex_std: float = Field(0.25, ge=0, le=1.5, description="lateral apex offset std [m]")
    apex_bias: float = Field(0.1, ge=-0.5, le=1.0, description="mean apex offset towards the outside of the corner [m]")
    entry_std: float = Field(
        0.0,
        ge=0,
        le=1.5,
        description="lateral turn-in offset std [m]: the line at the brake point, blended to the "
        "apex and back to the straight; 0: the same turn-in every lap",
    )
    exit_std: float = Field(
        0.0, ge=0, le=1.5, description="lateral exit offset std [m], as entry_std at the exit point"
    )
    corner_speed_std: float = Field(0.004, ge=0, le=0.03, description="corner speed factor std [-]")
    lap_pace_std: float = Field(0.002, ge=0, le=0.02, description="whole-lap speed factor std [-]")
    # -- mistakes (per corner and lap)
    mistake_rate: float = Field(0.01, ge=0, le=0.2, description="chance of a mistake per corner [-]")
    early_lift: float = Field(25.0, ge=0, le=80, description="an early lift: brake point earlier by [m]")
    late_throttle: float = Field(
        12.0,
        ge=0,
        le=60,
        description="a late brake (as late as the envelope allows) unsettles the car: back on "
        "the throttle later by [m]",
    )
    missed_apex: float = Field(1.0, ge=0, le=3, description="a missed apex: wide by [m], and 1 % slower")


PERSONAS: dict[str, Persona] = {
    p.name: p
    for p in (
        Persona(
            name="smooth",
            description="minimum-curvature line, early and gentle on the brakes, smooth hands, rarely errs",
            grip_use=0.975,
            brake_use=0.97,
            trail_braking=0.8,
            throttle_exponent=0.85,
            throttle_rate=3.0,
            brake_release_rate=4.0,
            near_time=0.32,
            reaction_delay=0.07,
            neuromuscular_lag=0.07,
            steer_noise=0.006,
            pedal_noise=0.015,
            brake_point_std=3.0,
            throttle_point_std=3.0,
            apex_std=0.3,
            apex_bias=0.1,
            corner_speed_std=0.006,
            lap_pace_std=0.008,
            mistake_rate=0.008,
        ),
        Persona(
            name="aggressive",
            description="late apex, brakes late and deep into the corner, quick on the throttle, busy hands, errs more",
            apex_shift=4.0,
            grip_use=0.982,
            brake_use=0.978,
            trail_braking=0.88,
            throttle_exponent=0.92,
            throttle_rate=5.0,
            brake_release_rate=8.0,
            near_time=0.28,
            reaction_delay=0.08,
            neuromuscular_lag=0.05,
            steer_noise=0.012,
            pedal_noise=0.03,
            brake_point_std=4.0,
            throttle_point_std=4.0,
            apex_std=0.35,
            apex_bias=0.15,
            corner_speed_std=0.007,
            lap_pace_std=0.008,
            mistake_rate=0.015,
        ),
        Persona(
            name="geometric",
            description="shorter line (half an elastic band that is mostly contraction), early apex, "
            "consistent and measured",
            shortest_path_blend=0.5,
            apex_shift=-3.0,
            grip_use=0.98,
            brake_use=0.975,
            trail_braking=0.85,
            throttle_exponent=0.9,
            throttle_rate=4.0,
            brake_release_rate=6.0,
            near_time=0.3,
            reaction_delay=0.09,
            neuromuscular_lag=0.06,
            steer_noise=0.009,
            pedal_noise=0.02,
            brake_point_std=3.0,
            throttle_point_std=3.0,
            apex_std=0.3,
            apex_bias=0.1,
            corner_speed_std=0.006,
            lap_pace_std=0.008,
            mistake_rate=0.012,
        ),
    )
}


def persona_names() -> tuple[str, ...]:
    """Names of the shipped personas, in registry order."""
    return tuple(PERSONAS)


def get_persona(persona: str | Persona) -> Persona:
    """The persona itself, a shipped one by name, or one read from a `.toml` file path."""
    if isinstance(persona, Persona):
        return persona
    if persona in PERSONAS:
        return PERSONAS[persona]
    if str(persona).endswith(".toml"):
        return load_persona(persona)
    raise ConfigError(f"unknown persona '{persona}'; known: {', '.join(PERSONAS)} (or a .toml file)")


def load_persona(path: str | Path, *, base: str | None = None) -> Persona:
    """A persona from a TOML file of `Persona` fields, over a shipped persona `base` if given
    (or named by the file's own `base` key, e.g. ``base = "smooth"`` and the fields it changes).

    Raises `ConfigError` naming the file and the field for a syntax error or an invalid value.
    """
    path = Path(path)
    data = read_toml(path, what="persona file")
    name = data.get("name", path.stem)
    base = base if base is not None else data.pop("base", None)
    if base is not None:
        if base not in PERSONAS:
            raise ConfigError(f"{path}: base: unknown persona {base!r}; known: {', '.join(PERSONAS)}")
        data = get_persona(base).model_dump() | data
    data["name"] = name
    return validate_model(Persona, data, str(path))
