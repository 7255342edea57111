"""An example vehicle FMU and its mapping: a kinematic bicycle with the av21's figures, built from Python.

Built on the spot (no downloaded binary), so tests and `promod bench` can drive a real
co-simulation FMU through `FmuVehicle`; `EXAMPLE_MAPPING` is the template of a mapping file.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from promod.errors import ConfigError

__all__ = ["EXAMPLE_MAPPING", "build_example_fmu", "example_source"]

_PHYSICS = """
    def _advance(self, h):
        n = max(1, int(round(h / 1e-3)))
        dt = h / n
        delta = max(-self.max_steer, min(self.max_steer, self.steer_wheel / self.ratio))
        thr = max(0.0, min(1.0, self.throttle))
        brk = max(0.0, min(1.0, self.brake))
        for _ in range(n):
            v = self.vx
            drive = thr * min(self.f_max, self.power / max(v, 1.0)) / self.mass
            resist = self.c_drag * v * v + (self.c_roll if v > 0.0 else 0.0)
            brake = min(brk * self.a_brake, self.b_grip + self.k_brake * v * v) if v > 0.0 else 0.0
            a = drive - brake - resist
            v_new = max(0.0, v + a * dt)
            r_kin = v_new * math.tan(delta) / self.wheelbase
            ay_max = self.ay_max + self.k_grip * v_new * v_new
            if abs(v_new * r_kin) > ay_max:
                r_kin = math.copysign(ay_max / max(v_new, 1e-9), r_kin)
            r = self.r + (r_kin - self.r) * dt / self.tau_yaw
            self.yaw += r * dt
            self.x += v_new * math.cos(self.yaw) * dt
            self.y += v_new * math.sin(self.yaw) * dt
            self.ax = (v_new - v) / dt
            self.ay = v_new * r
            self.vx, self.r, self.delta = v_new, r, delta
        self.gear = 1.0 + sum(1.0 for v_up in self.shift_speeds if self.vx > v_up)

    def exit_initialization_mode(self):
        self.x, self.y, self.yaw, self.vx, self.r = self.x0, self.y0, self.yaw0, self.vx0, self.r0
        self.ax = self.ay = self.delta = 0.0
        self.gear = 1.0 + sum(1.0 for v_up in self.shift_speeds if self.vx > v_up)
        return {ok}

    def do_step(self, current_time, step_size):
        self._advance(step_size)
        return True
"""

_TEMPLATE = """import math

from {module} import {base}, {causality}, {variability}, {real}


class {name}({base}):
    author = "promod"
    description = "kinematic bicycle with a grip limit, the av21's figures (promod's example vehicle FMU)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.ratio, self.max_steer, self.wheelbase = 15.0, 0.279, 2.9718
        self.mass, self.power, self.f_max = 790.0, 0.92 * 353e3, 8150.0
        self.c_drag, self.c_roll = 0.5 * 1.225 * 0.8581 / 790.0, 0.012 * 9.80665
        self.a_brake, self.b_grip, self.k_brake = 40.0, 15.4, 0.00258
        self.ay_max, self.k_grip = 19.64, 0.0014
        self.shift_speeds = (27.4, 42.7, 57.9, 71.7, 83.3)
        self.tau_yaw = 0.08
        self.x0 = self.y0 = self.yaw0 = self.vx0 = self.r0 = 0.0
        self.steer_wheel = self.throttle = self.brake = 0.0
        self.x = self.y = self.yaw = self.vx = self.vy = self.r = 0.0
        self.ax = self.ay = self.delta = 0.0
        self.gear = 1.0
        {extra}
        for name in ("steer_wheel", "throttle", "brake"):
            self.register_variable({real}(name, causality={causality}.input))
        for name in ("x0", "y0", "yaw0", "vx0", "r0", "tau_yaw", "ratio", "max_steer", "wheelbase", "ay_max"):
            self.register_variable({real}(name, causality={causality}.parameter, variability={variability}.tunable))
        for name in ("x", "y", "yaw", "vx", "vy", "r", "ax", "ay", "gear", "delta"):
            self.register_variable({real}(name, causality={causality}.output))
"""

#: The mapping of the example FMU (a `FmuMapping` TOML): promod name = FMU variable name.
EXAMPLE_MAPPING = """\
# promod input / state = FMU variable (see promod.vehicle.fmu.FmuMapping)
dt = 0.001                 # promod's physics step [s]; one doStep per control period
steering_ratio = 15.0
max_steer = 0.279          # road-wheel lock [rad]
wheelbase = 2.9718         # [m]

[inputs]                   # causality "input"
steer = "steer_wheel"      # steering-wheel angle [rad]
throttle = "throttle"
brake = "brake"

[states]                   # causality "output" (or "local"); x..r first, ax, ay, gear, steer needed
x = "x"
y = "y"
yaw = "yaw"
vx = "vx"
vy = "vy"
r = "r"
ax = "ax"
ay = "ay"
gear = "gear"
steer = "delta"            # road-wheel angle [rad]

[start]                    # causality "parameter": where initial_state puts the car
x = "x0"
y = "y0"
yaw = "yaw0"
vx = "vx0"
r = "r0"
"""


def example_source(fmi_version: int = 2) -> str:
    """Python source of the example slave for pythonfmu (FMI 2) or pythonfmu3 (FMI 3)."""
    if fmi_version == 2:
        names = dict(
            module="pythonfmu",
            base="Fmi2Slave",
            causality="Fmi2Causality",
            variability="Fmi2Variability",
            real="Real",
            extra="",
            ok="None",
            name="PointMassCar",
        )
    elif fmi_version == 3:
        names = dict(
            module="pythonfmu3",
            base="Fmi3Slave",
            causality="Fmi3Causality",
            variability="Fmi3Variability",
            real="Float64",
            ok="None",
            name="PointMassCar3",
            extra='self.time = 0.0\n        self.register_variable(Float64("time", '
            "causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous))",
        )
    else:
        raise ConfigError(f"example FMU: fmi_version must be 2 or 3, got {fmi_version}")
    return _TEMPLATE.format(**names) + _PHYSICS.format(ok=names["ok"])


def build_example_fmu(out_dir: str | Path, *, fmi_version: int = 2) -> Path:
    """Build `PointMassCar.fmu` (FMI 2) or `PointMassCar3.fmu` (FMI 3) in `out_dir`, with
    pythonfmu or pythonfmu3 (the `test` extra).

    Returns the FMU path. Raises `ConfigError` when the builder is not installed or fails.

    The FMU is built on the spot with pythonfmu (FMI 2) or pythonfmu3 (FMI 3) from the slave source
    (`example_source`; no downloaded binary). `EXAMPLE_MAPPING` is the template of a mapping file:
    promod's inputs and states on one side, the FMU's variable names on the other.

    Physics (1 kHz Euler substeps inside each doStep): road-wheel angle = steering-wheel angle /
    ratio, clipped to the lock; longitudinal a = throttle·min(F_x,max, η·P/v)/m − min(brake·a_b,
    b_0 + k_b·v²) − c_d·v² − c_r·g; yaw rate the kinematic v·tan(δ)/L, capped so that v·r stays
    within the grip a_y,max + k_y·v²; gear (a diagnostic output) from speed at the shift points.

    The figures are the av21 preset's (`vehicle/presets/av21.toml`): mass, power and driveline
    efficiency, drag area, rolling resistance, wheelbase, steering ratio and lock, the pedal's
    brake torque (a_b: 10 kN m at full pedal) and the speeds where its gears reach the shift-up
    rpm; traction (1.05 g), the braking and the lateral grip the tires allow are fitted
    to its envelope (`envelope_from_vehicle`: lateral 20.9 / 23.7 / 26.5 m/s² and full braking
    17.7 / 22.3 / 28.0 m/s² at 30 / 50 / 70 m/s). No tires: no sideslip (vy = 0), no slip losses.
    """
    module = "pythonfmu" if fmi_version == 2 else "pythonfmu3"
    source = example_source(fmi_version)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # the FMU imports its script by module name: the FMI 3 car has its own, so that both FMUs
    # can run in one Python process (a second "PointMassCar" would get the first one's class)
    name = "PointMassCar" if fmi_version == 2 else "PointMassCar3"
    script = out / f"{name}.py"
    script.write_text(source, encoding="utf-8")
    try:
        __import__(module)
    except ImportError:
        raise ConfigError(f"building the example FMU needs {module}: pip install {module}") from None
    proc = subprocess.run(
        [sys.executable, "-m", module, "build", "-f", str(script), "-d", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    fmu = out / f"{name}.fmu"
    if proc.returncode != 0 or not fmu.is_file():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise ConfigError(f"{module} build of {script} failed: {tail[0]}")
    return fmu
