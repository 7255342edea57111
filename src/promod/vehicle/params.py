"""Race-car parameters and setups: typed, validated, loaded from TOML presets.

`VehicleParams` is what a preset file holds (`vehicle/presets/*.toml`, each figure cited there);
a `Setup` (brake bias, aero balance, downforce, grip, power, mass) is applied over a preset and
the result re-validated with `model_validate`. Every bad value becomes one `ConfigError` line
that names the field.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from promod._io import read_toml, validate_model
from promod.errors import ConfigError
from promod.vehicle.layout import MAX_CURVE, MAX_GEARS

__all__ = [
    "AeroParams",
    "BrakeParams",
    "ChassisParams",
    "PowertrainParams",
    "Setup",
    "SteeringParams",
    "TireParams",
    "TractionControlParams",
    "VehicleParams",
    "load_preset",
    "preset_names",
]

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class ChassisParams(BaseModel):
    """Rigid body and geometry."""

    model_config = _FROZEN
    mass: float = Field(gt=0, description="total mass incl. fluids (and driver, if any) [kg]")
    yaw_inertia: float = Field(gt=0, description="yaw moment of inertia about the CoG [kg m²]")
    wheelbase: float = Field(gt=0, description="front-to-rear axle distance [m]")
    cg_to_front: float = Field(gt=0, description="CoG distance behind the front axle [m]")
    cg_height: float = Field(ge=0, description="CoG height above ground [m]")
    track_front: float = Field(gt=0, description="front track width [m]")
    track_rear: float = Field(gt=0, description="rear track width [m]")
    lltd_front: float = Field(0.5, ge=0, le=1, description="share of the lateral load transfer on the front axle [-]")

    @model_validator(mode="after")
    def _cg_inside(self) -> ChassisParams:
        if self.cg_to_front >= self.wheelbase:
            raise ValueError(f"cg_to_front ({self.cg_to_front} m) must be below the wheelbase ({self.wheelbase} m)")
        return self


class AeroParams(BaseModel):
    """Drag and downforce, both ∝ ½ρv²."""

    model_config = _FROZEN
    cda: float = Field(ge=0, description="drag area Cd·A [m²]")
    cla_front: float = Field(ge=0, description="front downforce area Cl·A [m²]; > 0 pushes down")
    cla_rear: float = Field(ge=0, description="rear downforce area Cl·A [m²]; > 0 pushes down")
    air_density: float = Field(1.225, gt=0, description="air density ρ [kg/m³]")


class TireParams(BaseModel):
    """MF-simple (Pacejka B, C, D, E) tires with load sensitivity, and the wheels they sit on.

    Peak friction μ(Fz) = D·λμ·(1 + ε·(Fz − Fz0)/Fz0) per direction; combined slip by the
    normalised-slip (similarity) method with reference slips `slip_ref_long`, `slip_ref_lat`.
    """

    model_config = _FROZEN
    radius: float = Field(gt=0, description="loaded rolling radius [m]")
    inertia_front: float = Field(gt=0, description="spin inertia of one front wheel [kg m²]")
    inertia_rear: float = Field(
        gt=0, description="spin inertia of one rear wheel incl. its share of the driveline [kg m²]"
    )
    b_lat: float = Field(gt=0, description="lateral stiffness factor B [1/rad]")
    c_lat: float = Field(gt=0, lt=2, description="lateral shape factor C [-]")
    d_lat: float = Field(gt=0, description="lateral peak friction D at Fz0 [-]")
    e_lat: float = Field(le=1, description="lateral curvature factor E [-]")
    b_long: float = Field(gt=0, description="longitudinal stiffness factor B [-]")
    c_long: float = Field(gt=0, lt=2.5, description="longitudinal shape factor C [-]")
    d_long: float = Field(gt=0, description="longitudinal peak friction D at Fz0 [-]")
    e_long: float = Field(le=1, description="longitudinal curvature factor E [-]")
    fz0: float = Field(gt=0, description="nominal vertical load Fz0 of the fit [N]")
    eps_lat: float = Field(le=0, gt=-1, description="lateral load sensitivity ε of D [-]")
    eps_long: float = Field(le=0, gt=-1, description="longitudinal load sensitivity ε of D [-]")
    lambda_mu_lat: float = Field(1.0, gt=0, description="MF friction scaling λμy applied to d_lat (fit-to-track) [-]")
    lambda_mu_long: float = Field(1.0, gt=0, description="MF friction scaling λμx applied to d_long (fit-to-track) [-]")
    slip_ref_lat: float = Field(gt=0, description="slip angle (tan α) treated as saturated in combined slip [-]")
    slip_ref_long: float = Field(gt=0, description="slip ratio κ treated as saturated in combined slip (≈ peak) [-]")
    rolling_resistance: float = Field(0.012, ge=0, description="rolling resistance coefficient [-]")
    v_low: float = Field(2.0, ge=0.5, le=10, description="slip regularisation speed: slip denominators ≥ v_low [m/s]")


class PowertrainParams(BaseModel):
    """Engine full-load curve, sequential gearbox with automatic shifting, rear-wheel drive."""

    model_config = _FROZEN
    torque_curve_rpm: tuple[float, ...] = Field(
        min_length=2, max_length=MAX_CURVE, description="engine speeds of the full-load curve [rpm]"
    )
    torque_curve_nm: tuple[float, ...] = Field(
        min_length=2, max_length=MAX_CURVE, description="full-load engine torque per speed [N m]"
    )
    power_scale: float = Field(1.0, gt=0, description="multiplies the full-load torque curve [-]")
    gear_ratios: tuple[float, ...] = Field(
        min_length=1, max_length=MAX_GEARS, description="gearbox ratios, first gear first [-]"
    )
    final_drive: float = Field(gt=0, description="final drive ratio [-]")
    efficiency: float = Field(0.9, gt=0, le=1, description="driveline efficiency [-]")
    rev_limit_rpm: float = Field(gt=0, description="rev limiter: torque fades to 0 here [rpm]")
    launch_rpm: float = Field(ge=0, description="below this the clutch slips: the engine holds this speed [rpm]")
    shift_up_rpm: float = Field(gt=0, description="automatic upshift speed [rpm]")
    shift_down_rpm: float = Field(gt=0, description="automatic downshift speed [rpm]")
    shift_time: float = Field(0.05, ge=0, description="torque interruption per gear change [s]")
    shift_hold: float = Field(0.25, ge=0, description="least time between gear changes [s]")
    engine_brake_torque: float = Field(
        0.0, ge=0, description="engine drag torque at closed throttle [N m] (at the crank)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> PowertrainParams:
        if len(self.torque_curve_rpm) != len(self.torque_curve_nm):
            raise ValueError(
                f"torque_curve_rpm has {len(self.torque_curve_rpm)} points but torque_curve_nm "
                f"has {len(self.torque_curve_nm)}"
            )
        if any(b <= a for a, b in zip(self.torque_curve_rpm, self.torque_curve_rpm[1:], strict=False)):
            raise ValueError("torque_curve_rpm must be strictly ascending")
        if any(t < 0 for t in self.torque_curve_nm):
            raise ValueError("torque_curve_nm must be ≥ 0")
        if any(r <= 0 for r in self.gear_ratios) or any(
            b >= a for a, b in zip(self.gear_ratios, self.gear_ratios[1:], strict=False)
        ):
            raise ValueError("gear_ratios must be positive and strictly descending")
        if not self.shift_down_rpm < self.shift_up_rpm <= self.rev_limit_rpm:
            raise ValueError("need shift_down_rpm < shift_up_rpm ≤ rev_limit_rpm")
        return self


class BrakeParams(BaseModel):
    """Friction brakes; no ABS, so too much pedal locks wheels."""

    model_config = _FROZEN
    max_torque: float = Field(gt=0, description="total brake torque of all four wheels at full pedal [N m]")
    bias_front: float = Field(gt=0, lt=1, description="front share of the brake torque [-]")


class SteeringParams(BaseModel):
    """Steering-wheel to road-wheel map (both front wheels at the same angle)."""

    model_config = _FROZEN
    ratio: float = Field(gt=0, description="steering-wheel angle / road-wheel angle [-]")
    max_road_wheel_angle: float = Field(gt=0, lt=1.2, description="road-wheel angle limit [rad]")


class TractionControlParams(BaseModel):
    """Traction control, the only assist: cuts engine torque when a driven wheel over-spins."""

    model_config = _FROZEN
    enabled: bool = Field(True, description="traction control on")
    slip_target: float = Field(gt=0, lt=1, description="driven-wheel slip ratio where the cut starts [-]")
    slip_band: float = Field(gt=0, lt=1, description="slip above target that cuts all torque [-]")


class VehicleParams(BaseModel):
    """All parameters of the race car, as one preset file holds them."""

    model_config = _FROZEN
    name: str = Field(description="preset name")
    description: str = Field("", description="what the car is and where its figures come from")
    chassis: ChassisParams
    aero: AeroParams
    tire: TireParams
    powertrain: PowertrainParams
    brakes: BrakeParams
    steering: SteeringParams
    traction_control: TractionControlParams

    def to_array(self):
        """The packed float64 parameter array the kernels read (`layout.params_to_array`)."""
        from promod.vehicle.layout import params_to_array

        return params_to_array(self)

    def with_setup(self, setup: Setup | dict | None) -> VehicleParams:
        """These parameters with `setup` applied, re-validated (`ConfigError` on a bad field)."""
        if setup is None:
            return self
        setup = _validate(Setup, setup, "setup")
        return _validate(VehicleParams, setup.apply_to(self.model_dump()), f"preset '{self.name}'")


class Setup(BaseModel):
    """Setup changes for a setup study, applied over a preset.

    Absolute values replace the preset's (`None` keeps it); scales multiply it.
    """

    model_config = _FROZEN
    brake_bias: float | None = Field(None, gt=0, lt=1, description="front share of brake torque [-]")
    aero_balance: float | None = Field(None, ge=0, le=1, description="front share of the total downforce area [-]")
    downforce_scale: float = Field(1.0, ge=0, description="multiplies front and rear Cl·A [-]")
    grip_scale: float = Field(1.0, gt=0, description="multiplies the tire friction λμ (both directions) [-]")
    power_scale: float = Field(1.0, gt=0, description="multiplies the engine torque curve [-]")
    mass: float | None = Field(None, gt=0, description="total mass [kg] (yaw inertia kept)")

    def apply_to(self, data: dict[str, Any]) -> dict[str, Any]:
        """A copy of a `VehicleParams.model_dump()` dict with this setup applied."""
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
        if self.brake_bias is not None:
            d["brakes"]["bias_front"] = self.brake_bias
        aero = d["aero"]
        if self.aero_balance is not None:
            total = aero["cla_front"] + aero["cla_rear"]
            aero["cla_front"], aero["cla_rear"] = (total * self.aero_balance, total * (1.0 - self.aero_balance))
        aero["cla_front"] *= self.downforce_scale
        aero["cla_rear"] *= self.downforce_scale
        d["tire"]["lambda_mu_lat"] = d["tire"].get("lambda_mu_lat", 1.0) * self.grip_scale
        d["tire"]["lambda_mu_long"] = d["tire"].get("lambda_mu_long", 1.0) * self.grip_scale
        d["powertrain"]["power_scale"] = d["powertrain"].get("power_scale", 1.0) * self.power_scale
        if self.mass is not None:
            d["chassis"]["mass"] = self.mass
        return d


def _validate(model: type[BaseModel], data: Any, where: str) -> Any:
    """`model.model_validate(data)`, with a pydantic error turned into one `ConfigError` line."""
    return validate_model(model, data, where, all_errors=True)


_PRESETS = resources.files("promod.vehicle") / "presets"


def preset_names() -> list[str]:
    """Names of the shipped presets (files `vehicle/presets/<name>.toml`)."""
    files = (p.name for p in _PRESETS.iterdir())
    return sorted(n.removesuffix(".toml") for n in files if n.endswith(".toml"))


def load_preset(name: str, setup: Setup | dict | None = None) -> VehicleParams:
    """Parameters of a shipped preset (or of a TOML file path), with an optional setup applied.

    Raises `ConfigError` naming the preset and the field for an unknown preset, a TOML syntax
    error, or any invalid value.
    """
    path = Path(name)
    if name.endswith(".toml") and path.is_file():
        data, where = read_toml(path, what="vehicle preset"), str(path)
    else:
        res = _PRESETS / f"{name}.toml"
        if not res.is_file():
            known = ", ".join(preset_names())
            raise ConfigError(f"unknown vehicle preset '{name}'; known: {known}")
        with resources.as_file(res) as file:
            data, where = read_toml(file, what="vehicle preset"), f"preset '{name}'"
    data = _inherit(data, where, seen=(name,))
    return _validate(VehicleParams, data, where).with_setup(setup)


def _inherit(data: dict[str, Any], where: str, *, seen: tuple[str, ...]) -> dict[str, Any]:
    """A preset with `base = "<preset>"`: the base preset's tables, overridden field by field.

    A changed car (less grip, less downforce, more power) is a few figures away from its base;
    a full copy would drift from the base whenever a base figure is corrected. Only the figures
    that differ are written (`[tire] lambda_mu_lat = ...`); every table of the base is kept,
    and the result is validated as a whole. Bases may chain, but not in a circle.
    """
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{where}: base must be a preset name, got {base!r}")
    if base in seen:
        raise ConfigError(f"{where}: base presets form a circle: {' -> '.join((*seen, base))}")
    res = _PRESETS / f"{base}.toml"
    if not res.is_file():
        raise ConfigError(f"{where}: unknown base preset '{base}'; known: {', '.join(preset_names())}")
    with resources.as_file(res) as file:
        raw = read_toml(file, what="vehicle preset")
    parent = _inherit(raw, f"preset '{base}'", seen=(*seen, base))
    merged = dict(parent)
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(parent.get(key), dict):
            merged[key] = {**parent[key], **value}
        else:
            merged[key] = value
    return merged
