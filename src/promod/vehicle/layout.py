"""Array layouts of the vehicle kernels, written once: state, inputs and packed parameters.

The compiled kernels see a car as three float64 arrays: its state (`STATE_FIELDS`), its inputs
(`STEER`, `THROTTLE`, `BRAKE`) and the packed parameters (`PARAM_FIELDS`, from
`params_to_array`). Every index a kernel uses is a constant defined here, never a bare number.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from promod._types import FloatArray

if TYPE_CHECKING:
    from promod.vehicle.params import VehicleParams

#: Standard gravity [m/s²], used for weight and for figures quoted in g.
G0 = 9.80665
#: Most gears and torque-curve points a parameter array holds.
MAX_GEARS = 8
MAX_CURVE = 16

STATE_FIELDS: tuple[str, ...] = (
    "x",  # world position [m]
    "y",  # world position [m]
    "yaw",  # heading of the body x axis [rad], counter-clockwise from world x
    "vx",  # body-frame velocity of the CoG, forward [m/s]
    "vy",  # body-frame velocity of the CoG, to the left [m/s]
    "r",  # yaw rate [rad/s], counter-clockwise positive
    "ax",  # body-frame acceleration (accelerometer) forward [m/s²], diagnostic, every substep
    "ay",  # body-frame acceleration (accelerometer) to the left [m/s²], diagnostic
    "gear",  # engaged gear, 1-based, as float
    "steer",  # road-wheel angle actually applied [rad], positive turns left
    "omega_fl",  # wheel spin rates [rad/s], positive rolling forward
    "omega_fr",
    "omega_rl",
    "omega_rr",
    "engine_speed",  # engine speed [rad/s], diagnostic (clutch slip below launch speed)
    "shift_timer",  # time since the last gear change [s] (capped at 10 s)
    "tc_factor",  # traction-control torque factor [0, 1] of the last substep, diagnostic
)
N_STATE = len(STATE_FIELDS)
(
    X,
    Y,
    YAW,
    VX,
    VY,
    R,
    AX,
    AY,
    GEAR,
    STEER_ANGLE,
    OMEGA_FL,
    OMEGA_FR,
    OMEGA_RL,
    OMEGA_RR,
    ENGINE_SPEED,
    SHIFT_TIMER,
    TC_FACTOR,
) = range(N_STATE)

INPUT_FIELDS: tuple[str, ...] = ("steer", "throttle", "brake")
#: Inputs: steering-wheel angle [rad] (positive turns left), throttle and brake pedal [0, 1].
STEER, THROTTLE, BRAKE = 0, 1, 2
N_INPUT = len(INPUT_FIELDS)

PARAM_FIELDS: tuple[str, ...] = (
    # chassis
    "mass",
    "iz",
    "wheelbase",
    "lf",
    "lr",
    "h_cg",
    "track_f",
    "track_r",
    "lltd_f",
    # aero
    "cda",
    "cla_f",
    "cla_r",
    "rho",
    # tires and wheels
    "radius",
    "inertia_f",
    "inertia_r",
    "b_lat",
    "c_lat",
    "d_lat",
    "e_lat",
    "b_long",
    "c_long",
    "d_long",
    "e_long",
    "fz0",
    "eps_lat",
    "eps_long",
    "slip_ref_lat",
    "slip_ref_long",
    "crr",
    "v_low",
    # powertrain
    "n_gears",
    *(f"gear_{i}" for i in range(1, MAX_GEARS + 1)),
    "final_drive",
    "efficiency",
    "n_curve",
    *(f"curve_w_{i}" for i in range(MAX_CURVE)),  # full-load curve speeds [rad/s]
    *(f"curve_t_{i}" for i in range(MAX_CURVE)),  # full-load curve torques [N m]
    "rev_limit",
    "launch_speed",
    "shift_up",
    "shift_down",
    "shift_time",
    "shift_hold",
    "engine_brake",
    # brakes, steering, traction control
    "brake_torque",
    "brake_bias",
    "steering_ratio",
    "max_steer",
    "tc_on",
    "tc_slip",
    "tc_band",
    # constant
    "g",
)
N_PARAM = len(PARAM_FIELDS)
_P = {name: i for i, name in enumerate(PARAM_FIELDS)}

P_MASS, P_IZ, P_WHEELBASE, P_LF, P_LR = _P["mass"], _P["iz"], _P["wheelbase"], _P["lf"], _P["lr"]
P_H_CG, P_TRACK_F, P_TRACK_R, P_LLTD_F = _P["h_cg"], _P["track_f"], _P["track_r"], _P["lltd_f"]
P_CDA, P_CLA_F, P_CLA_R, P_RHO = _P["cda"], _P["cla_f"], _P["cla_r"], _P["rho"]
P_RADIUS, P_INERTIA_F, P_INERTIA_R = _P["radius"], _P["inertia_f"], _P["inertia_r"]
P_B_LAT, P_C_LAT, P_D_LAT, P_E_LAT = _P["b_lat"], _P["c_lat"], _P["d_lat"], _P["e_lat"]
P_B_LONG, P_C_LONG, P_D_LONG, P_E_LONG = _P["b_long"], _P["c_long"], _P["d_long"], _P["e_long"]
P_FZ0, P_EPS_LAT, P_EPS_LONG = _P["fz0"], _P["eps_lat"], _P["eps_long"]
P_SLIP_REF_LAT, P_SLIP_REF_LONG = _P["slip_ref_lat"], _P["slip_ref_long"]
P_CRR, P_V_LOW = _P["crr"], _P["v_low"]
P_N_GEARS, P_GEAR_1 = _P["n_gears"], _P["gear_1"]  # gear k (1-based) at P_GEAR_1 + k - 1
P_FINAL_DRIVE, P_EFFICIENCY = _P["final_drive"], _P["efficiency"]
P_N_CURVE, P_CURVE_W0, P_CURVE_T0 = _P["n_curve"], _P["curve_w_0"], _P["curve_t_0"]
P_REV_LIMIT, P_LAUNCH_SPEED = _P["rev_limit"], _P["launch_speed"]
P_SHIFT_UP, P_SHIFT_DOWN = _P["shift_up"], _P["shift_down"]
P_SHIFT_TIME, P_SHIFT_HOLD, P_ENGINE_BRAKE = _P["shift_time"], _P["shift_hold"], _P["engine_brake"]
P_BRAKE_TORQUE, P_BRAKE_BIAS = _P["brake_torque"], _P["brake_bias"]
P_STEERING_RATIO, P_MAX_STEER = _P["steering_ratio"], _P["max_steer"]
P_TC_ON, P_TC_SLIP, P_TC_BAND = _P["tc_on"], _P["tc_slip"], _P["tc_band"]
P_G = _P["g"]

_RPM = np.pi / 30.0  # rpm → rad/s


def params_to_array(params: VehicleParams) -> FloatArray:
    """Pack validated parameters into the kernels' float64 array, shape (N_PARAM,).

    Engine speeds are converted from rpm to rad/s here; setup scalings are already applied in
    `params` (see `promod.vehicle.Setup`).
    """
    c, a, t, pt = params.chassis, params.aero, params.tire, params.powertrain
    b, s, tc = params.brakes, params.steering, params.traction_control
    p = np.zeros(N_PARAM)
    v = {
        "mass": c.mass,
        "iz": c.yaw_inertia,
        "wheelbase": c.wheelbase,
        "lf": c.cg_to_front,
        "lr": c.wheelbase - c.cg_to_front,
        "h_cg": c.cg_height,
        "track_f": c.track_front,
        "track_r": c.track_rear,
        "lltd_f": c.lltd_front,
        "cda": a.cda,
        "cla_f": a.cla_front,
        "cla_r": a.cla_rear,
        "rho": a.air_density,
        "radius": t.radius,
        "inertia_f": t.inertia_front,
        "inertia_r": t.inertia_rear,
        "b_lat": t.b_lat,
        "c_lat": t.c_lat,
        "d_lat": t.d_lat * t.lambda_mu_lat,
        "e_lat": t.e_lat,
        "b_long": t.b_long,
        "c_long": t.c_long,
        "d_long": t.d_long * t.lambda_mu_long,
        "e_long": t.e_long,
        "fz0": t.fz0,
        "eps_lat": t.eps_lat,
        "eps_long": t.eps_long,
        "slip_ref_lat": t.slip_ref_lat,
        "slip_ref_long": t.slip_ref_long,
        "crr": t.rolling_resistance,
        "v_low": t.v_low,
        "n_gears": len(pt.gear_ratios),
        "final_drive": pt.final_drive,
        "efficiency": pt.efficiency,
        "n_curve": len(pt.torque_curve_rpm),
        "rev_limit": pt.rev_limit_rpm * _RPM,
        "launch_speed": pt.launch_rpm * _RPM,
        "shift_up": pt.shift_up_rpm * _RPM,
        "shift_down": pt.shift_down_rpm * _RPM,
        "shift_time": pt.shift_time,
        "shift_hold": pt.shift_hold,
        "engine_brake": pt.engine_brake_torque,
        "brake_torque": b.max_torque,
        "brake_bias": b.bias_front,
        "steering_ratio": s.ratio,
        "max_steer": s.max_road_wheel_angle,
        "tc_on": 1.0 if tc.enabled else 0.0,
        "tc_slip": tc.slip_target,
        "tc_band": tc.slip_band,
        "g": G0,
    }
    for name, value in v.items():
        p[_P[name]] = value
    for k, ratio in enumerate(pt.gear_ratios):
        p[P_GEAR_1 + k] = ratio
    for k, (rpm, nm) in enumerate(zip(pt.torque_curve_rpm, pt.torque_curve_nm, strict=True)):
        p[P_CURVE_W0 + k] = rpm * _RPM
        p[P_CURVE_T0 + k] = nm * pt.power_scale
    return p
