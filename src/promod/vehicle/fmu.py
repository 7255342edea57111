"""`FmuVehicle`: a team's own vehicle model, exported as an FMI 2 or 3 co-simulation FMU.

Teams keep their vehicle models in their own tools and trade them as FMUs; this adapter puts one
behind the `VehicleModel` protocol with FMPy.
"""

from __future__ import annotations

import shutil
import tempfile
import tomllib
import weakref
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from promod._types import FloatArray
from promod.errors import ConfigError, DataError, ModelError

__all__ = ["FmuInputs", "FmuMapping", "FmuVehicle", "load_fmu_mapping"]

REQUIRED_STATES = ("x", "y", "yaw", "vx", "vy", "r", "ax", "ay", "gear", "steer")
REQUIRED_START = ("x", "y", "yaw", "vx")
_STATE_CAUSALITY = ("output", "local")
_MAX_POOLS = 4  # batch sizes whose instances are kept alive


class FmuInputs(BaseModel):
    """FMU input variables (causality "input") for promod's three inputs."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    steer: str = Field(description="steering-wheel angle [rad], positive turns left")
    throttle: str = Field(description="throttle pedal [0, 1]")
    brake: str = Field(description="brake pedal [0, 1]")


class FmuMapping(BaseModel):
    """How promod reads and drives an FMU (a TOML file; `vehicle.fmu_example.EXAMPLE_MAPPING`).

    `states` maps each promod state field to an FMU output (or a number: a constant, e.g. gear =
    1 for a car without gears); x, y, yaw, vx, vy, r come first in `state_fields`, then the others
    in file order; ax, ay, gear and steer (road-wheel angle) are needed too. `start` maps x, y,
    yaw, vx (and any other state field) to the FMU parameters that set the initial state.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    dt: float = Field(1e-3, gt=0, le=1e-3, description="promod physics step [s]; doStep is n·dt")
    steering_ratio: float = Field(gt=0, description="steering-wheel angle per road-wheel angle [-]")
    max_steer: float = Field(gt=0, description="road-wheel angle limit [rad]")
    wheelbase: float = Field(gt=0, description="axle distance [m]")
    inputs: FmuInputs
    states: dict[str, str | float]
    start: dict[str, str]
    parameters: dict[str, float] = Field(default_factory=dict, description="FMU parameter = value, set at start")


def load_fmu_mapping(path: str | Path) -> FmuMapping:
    """Read and validate a mapping TOML; `ConfigError` naming the file and field otherwise."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"FMU mapping {p}: no such file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"FMU mapping {p}: invalid TOML: {exc}") from None
    return _mapping(data, str(p))


def _mapping(data: Any, where: str) -> FmuMapping:
    if isinstance(data, FmuMapping):
        return data
    try:
        return FmuMapping.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "(top level)"
        raise ConfigError(f"FMU mapping {where}: {field}: {err['msg']}") from None


class _Car:
    """One FMU instance: one car."""

    __slots__ = ("fmu", "t", "last")

    def __init__(self, fmu) -> None:
        self.fmu, self.t, self.last = fmu, 0.0, None


def _free_cars(pool: list[_Car]) -> None:
    for car in pool:
        if car.fmu is not None:
            try:
                car.fmu.terminate()
                car.fmu.freeInstance()
            except Exception:  # an instance in error state: nothing more to free
                pass
            car.fmu = None


def _release(pools: dict[int, list[_Car]], directory: str) -> None:
    for pool in pools.values():
        _free_cars(pool)
    pools.clear()
    shutil.rmtree(directory, ignore_errors=True)


class FmuVehicle:
    """A co-simulation FMU (FMI 2 or 3) as a `VehicleModel`.

    Parameters
    ----------
    fmu : path
        The .fmu file.
    mapping : FmuMapping, dict or path
        The variable mapping (a TOML path is read with `load_fmu_mapping`).

    Raises
    ------
    ConfigError
        A mapped variable the FMU lacks, or one of the wrong causality; a mapping without the
        required states or start parameters.
    ModelError
        Not a co-simulation FMU of FMI 2 or 3, or an FMU that fails to instantiate.

    A TOML mapping (`FmuMapping`) names the FMU's variables for promod's inputs (steer, throttle,
    brake), its states and the parameters that place a car at its start. One FMU instance drives one
    car; a batch of B cars is B instances.

    The protocol is state in, state out, while an FMU keeps its state inside. An instance remembers
    the state it last produced: when `advance` is handed that state it steps on; any other state (a
    new run, a check's replay) re-initializes the instance from the `[start]` parameters. So the FMU's
    whole state must be what `[states]` reads and `[start]` can set (as for the example FMU,
    `vehicle/fmu_example.py`); hidden internal states restart from the FMU's own defaults.
    """

    def __init__(self, fmu: str | Path, mapping: FmuMapping | dict | str | Path) -> None:
        from fmpy import extract, read_model_description

        self.path = Path(fmu)
        if not self.path.is_file():
            raise ModelError(f"{self.path}: no such FMU file")
        where = str(mapping) if isinstance(mapping, str | Path) else "(given)"
        self.mapping = m = load_fmu_mapping(mapping) if isinstance(mapping, str | Path) else _mapping(mapping, where)
        try:
            md = read_model_description(str(self.path))
        except Exception as exc:  # FMPy raises plain exceptions for a broken archive
            raise ModelError(f"{self.path}: not a readable FMU ({exc})") from None
        self.fmi_version = int(str(md.fmiVersion).split(".")[0])
        if self.fmi_version not in (2, 3) or md.coSimulation is None:
            raise ModelError(
                f"{self.path}: needs an FMI 2 or 3 co-simulation FMU, got FMI {md.fmiVersion} "
                f"{'co-simulation' if md.coSimulation else 'model exchange only'}"
            )
        self._md = md
        variables = {v.name: v for v in md.modelVariables}
        self._where = f"{self.path.name} with mapping {where}"

        def ref(table: str, key: str, name: str, causalities: tuple[str, ...]) -> int:
            var = variables.get(name)
            if var is None:
                raise ConfigError(f"{self._where}: [{table}] {key} = {name!r}: the FMU has no variable {name!r}")
            if var.causality not in causalities:
                raise ConfigError(
                    f"{self._where}: [{table}] {key} = {name!r} has causality {var.causality!r}; "
                    f"it must be {' or '.join(causalities)}"
                )
            if var.type not in ("Real", "Float64"):
                raise ConfigError(f"{self._where}: [{table}] {key} = {name!r} is {var.type}; it must be a real")
            return int(var.valueReference)

        lacking = [f for f in REQUIRED_STATES if f not in m.states]
        if lacking:
            raise ConfigError(f"{self._where}: [states] lacks {lacking}; promod needs {list(REQUIRED_STATES)}")
        lacking = [f for f in REQUIRED_START if f not in m.start]
        if lacking:
            raise ConfigError(f"{self._where}: [start] lacks {lacking}; initial_state sets {list(REQUIRED_START)}")
        unknown = [f for f in m.start if f not in m.states]
        if unknown:
            raise ConfigError(f"{self._where}: [start] names {unknown}, which are not in [states]")
        self._in_vr = [ref("inputs", k, getattr(m.inputs, k), ("input",)) for k in ("steer", "throttle", "brake")]
        fields = list(REQUIRED_STATES[:6]) + [f for f in m.states if f not in REQUIRED_STATES[:6]]
        self.state_fields: tuple[str, ...] = tuple(fields)
        self.dt = float(m.dt)
        read = [(i, m.states[f]) for i, f in enumerate(fields) if isinstance(m.states[f], str)]
        self._out_cols = np.array([i for i, _ in read], dtype=np.int64)
        self._out_vr = [ref("states", fields[i], name, _STATE_CAUSALITY) for i, name in read]
        self._const = [(i, float(m.states[f])) for i, f in enumerate(fields) if not isinstance(m.states[f], str)]
        self._start = [(fields.index(f), ref("start", f, name, ("parameter",))) for f, name in m.start.items()]
        self._params = [(ref("parameters", k, k, ("parameter",)), float(v)) for k, v in m.parameters.items()]
        self._dir = tempfile.mkdtemp(prefix="promod-fmu-")
        self._pools: dict[int, list[_Car]] = {}
        # at close() or garbage collection: free the instances, then the extracted files
        self._finalizer = weakref.finalize(self, _release, self._pools, self._dir)
        extract(str(self.path), self._dir)
        self._serial = 0

    # -- protocol figures -------------------------------------------------------------------
    @property
    def steering_ratio(self) -> float:
        return float(self.mapping.steering_ratio)

    @property
    def max_steer(self) -> float:
        return float(self.mapping.max_steer)

    @property
    def wheelbase(self) -> float:
        return float(self.mapping.wheelbase)

    # -- instances --------------------------------------------------------------------------
    def _instance(self):
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self._serial += 1
        cls = FMU2Slave if self.fmi_version == 2 else FMU3Slave
        token = self._md.guid if self.fmi_version == 2 else self._md.instantiationToken
        try:
            fmu = cls(
                unzipDirectory=self._dir,
                modelIdentifier=self._md.coSimulation.modelIdentifier,
                instanceName=f"car{self._serial}",
                guid=token,
            )
            fmu.instantiate()
        except Exception as exc:
            raise ModelError(f"{self.path}: the FMU failed to instantiate ({exc})") from None
        return fmu

    def _pool(self, batch: int) -> list[_Car]:
        pool = self._pools.get(batch)
        if pool is None:
            if len(self._pools) >= _MAX_POOLS:
                self._free(self._pools.pop(next(iter(self._pools))))
            pool = self._pools[batch] = [_Car(None) for _ in range(batch)]
        return pool

    def _free(self, pool: list[_Car]) -> None:
        _free_cars(pool)

    def close(self) -> None:
        """Free every FMU instance and the extracted files."""
        self._finalizer()

    def _set(self, fmu, vrs: list[int], values) -> None:
        if self.fmi_version == 2:
            fmu.setReal(vrs, list(values))
        else:
            fmu.setFloat64(vrs, list(values))

    def _get(self, fmu, vrs: list[int]) -> list[float]:
        return fmu.getReal(vrs) if self.fmi_version == 2 else fmu.getFloat64(vrs)

    def _start_car(self, car: _Car, row: FloatArray) -> FloatArray:
        """(Re)initialize `car` at the state `row` (its [start] fields); the state it reports."""
        self._free([car])
        car.fmu = fmu = self._instance()
        try:
            if self.fmi_version == 2:
                fmu.setupExperiment(startTime=0.0)
            if self.fmi_version == 2:
                fmu.enterInitializationMode()
            else:
                fmu.enterInitializationMode(startTime=0.0)
            values = [(vr, v) for vr, v in self._params] + [(vr, float(row[i])) for i, vr in self._start]
            if values:  # in initialization mode: both FMI 2 and 3 take parameters there
                self._set(fmu, [vr for vr, _ in values], [v for _, v in values])
            fmu.exitInitializationMode()
        except Exception as exc:
            raise ModelError(f"{self.path}: the FMU failed to initialize ({exc})") from None
        car.t = 0.0
        return self._read(car, row)

    def _read(self, car: _Car, row: FloatArray) -> FloatArray:
        out = np.array(row, dtype=np.float64)
        out[self._out_cols] = self._get(car.fmu, self._out_vr)
        for i, v in self._const:
            out[i] = v
        car.last = out.copy()
        return out

    # -- VehicleModel -----------------------------------------------------------------------
    def initial_state(
        self,
        speed: FloatArray | float,
        *,
        x: FloatArray | float = 0.0,
        y: FloatArray | float = 0.0,
        yaw: FloatArray | float = 0.0,
    ) -> FloatArray:
        """States (B, n_state) of cars at rest pose (x, y, yaw) driving straight at `speed` (B,)."""
        v = np.atleast_1d(np.asarray(speed, dtype=np.float64))
        if v.ndim != 1 or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise DataError(f"initial_state: speed must be finite, ≥ 0, shape (B,), got {v!r}")
        rows = np.zeros((v.size, len(self.state_fields)))
        f = self.state_fields
        rows[:, f.index("x")], rows[:, f.index("y")], rows[:, f.index("yaw")] = np.broadcast_arrays(x, y, yaw, v)[:3]
        rows[:, f.index("vx")] = v
        pool = self._pool(v.size)
        return np.stack([self._start_car(car, row) for car, row in zip(pool, rows, strict=True)])

    def advance(self, state: FloatArray, inputs: FloatArray, n_substeps: int) -> FloatArray:
        """New states after n_substeps·dt [s] with inputs held; shapes (B, n_state), (B, 3)."""
        n = len(self.state_fields)
        state = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=np.float64)))
        inputs = np.ascontiguousarray(np.atleast_2d(np.asarray(inputs, dtype=np.float64)))
        if state.ndim != 2 or state.shape[1] != n:
            raise DataError(f"state must have shape (B, {n}), got {state.shape}")
        if inputs.shape != (state.shape[0], 3):
            raise DataError(f"inputs must have shape ({state.shape[0]}, 3), got {inputs.shape}")
        if int(n_substeps) != n_substeps or n_substeps < 0:
            raise DataError(f"n_substeps must be an integer ≥ 0, got {n_substeps}")
        out = np.empty_like(state)
        self.advance_into(state, inputs, int(n_substeps), out)
        return out

    def advance_into(self, state: FloatArray, inputs: FloatArray, n_substeps: int, out: FloatArray) -> None:
        """`advance` without validation into `out` (may be `state`): one doStep of n·dt per car.

        An FMU that fails a step leaves its car's state non-finite (the simulator's NUMERICAL).
        """
        pool = self._pool(state.shape[0])
        h = n_substeps * self.dt
        for b, car in enumerate(pool):
            row = state[b].copy()
            if n_substeps == 0 or not np.all(np.isfinite(row)):
                out[b] = row
                continue
            if car.last is None or not np.array_equal(row, car.last):
                self._start_car(car, row)
            u = inputs[b]
            try:
                self._set(car.fmu, self._in_vr, (u[0], min(max(u[1], 0.0), 1.0), min(max(u[2], 0.0), 1.0)))
                car.fmu.doStep(currentCommunicationPoint=car.t, communicationStepSize=h)
                car.t += h
                out[b] = self._read(car, row)
            except Exception:  # FMPy raises on an error status: a numerical failure of this car
                out[b] = np.nan
                car.last = None

    def __repr__(self) -> str:
        return f"FmuVehicle({self.path.name!r}, FMI {self.fmi_version}, dt={self.dt})"
