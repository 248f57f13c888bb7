# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
The thermal twin of the axis without ROS: what the ``thermal_model`` node does.

:class:`Twin` takes the raw CDR bytes of the input topics
(``sensor_msgs/JointState`` of the axis, ``sensor_msgs/Temperature`` per
sensor; see ``docs/data_contract.md``), checks every message, buffers the axis
positions and advances a :class:`~ballscrew_thermal.core.solver.ScrewModel`
on the message stamps along the piecewise linear path through them. It
computes the outputs (temperature and growth profiles, the offset at the
current position, the straight-line compensation, the predicted sensors),
the per-input health for ``/diagnostics``, and checkpoints its state.

What bad input gets (each rejected or handled, counted per reason, logged
at most once per ``log_period_s`` per input and reason):

* temperatures that are NaN/inf or outside ``[min_temperature_c,
  max_temperature_c]``, and ``frame_id`` values that do not name the
  topic's sensor: rejected;
* JointState without the configured joint, with a non-finite position or a
  position outside the travel (by more than ``travel_margin_m``):
  rejected;
* a stamp not after the previous one: rejected (a duplicate, or a small step
  back); a step back by more than ``max_backward_jump_s`` (a bag played in a
  loop) or forward by more than ``max_forward_jump_s``: a clock jump, the
  model restarts from the checkpoint when it fits the new time, else from
  the initial state, and says so;
* a gap between axis samples longer than ``max_gap_s``: the nut is taken to
  rest at its last position over the gap;
* bursts: samples are buffered and applied in one model step.

Times are seconds (float): message stamps for the model, the node's clock
(``receive_s``) for staleness.
"""


from __future__ import annotations

from bisect import bisect_right
import dataclasses
from dataclasses import dataclass
import math
import os
from pathlib import Path
import struct
import time
from typing import Any, Callable, TYPE_CHECKING

import numpy as np

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.effects import LiveEffects
from ballscrew_thermal.core.errors import BagError, ParameterError
from ballscrew_thermal.core.growth import deviation_positions_m, growth_at_m
from ballscrew_thermal.core.guard import GuardLimits, GuardVerdict, OffsetGuard
from ballscrew_thermal.core.monitor import Flag, ResidualMonitor
from ballscrew_thermal.core.observer import FLUXES, Observer, ObserverSettings, Reading
from ballscrew_thermal.core.params import load_machine, MachineModel
from ballscrew_thermal.core.solver import Grid, ScrewModel, SENSORS
from ballscrew_thermal.io.dataset import (
    decode_joint_state, decode_temperature, JOINT_STATE_TYPE, KNOWN_SENSORS, TEMPERATURE_TYPE)
from ballscrew_thermal.twin.buffer import InputBuffer
from ballscrew_thermal.twin.checkpoint import (
    Checkpoint, load_checkpoint, model_fingerprint, save_checkpoint)
from ballscrew_thermal.twin.health import (
    DiagStatus, ERROR, InputHealth, JOINT_INPUT, missed, OK, OutputHealth, STALE, Verdict, WARN)
from ballscrew_thermal.twin.params import (
    DYNAMIC_PARAMS, machine_file_path, machine_path, TwinParams)

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy.typing as npt

    FloatArray = npt.NDArray[np.float64]

#: Points over the travel at which the straight-line compensation is fitted.
COMPENSATION_POINTS = 81
#: Pending axis samples after which the model is advanced without waiting.
MAX_PENDING = 10000
#: Samples after which a periodic update steps even before ``min_step_s``: a step
#: over 1000 samples (1 s at 1 kHz) took ~25 ms, the offsets waited that long.
STEP_SAMPLES = 100
#: Outputs a controller applies: bounded by the guard, withheld when the model is bad.
OUTPUT_GUARDED = ('offset', 'linear_compensation')
_GUARD_RANK = {'ok': 0, 'warn': 1, 'error': 2}
#: Model seconds after a cold start within which the first air reading sets the start field.
COLD_AIR_WAIT_S = 60.0
#: The verdict on every message taken (one object for all).
ACCEPTED = Verdict(True)

Log = Callable[[str, str], None]


@dataclass(frozen=True)
class Outputs:
    """What the model says at its current time (None: withheld by the guard)."""

    stamp_s: float                  #: model time [s]
    x_m: float                      #: axis position the offset is for [m]
    temperature_c: FloatArray       #: per cell [degC]
    growth_m: FloatArray            #: per cell centre [m]
    offset_m: float | None          #: positioning offset at x_m [m]
    compensation: FloatArray | None  #: offset at reference [m], slope [m/m], reference x [m]
    predicted_c: Mapping[str, float]  #: model temperature of each modelled sensor [degC]
    #: the observer's x1..x3 and their sd [W/m^2] (None: no flux estimates)
    fluxes: FloatArray | None = None


class _StateView:
    """Per model state: what every offset of it needs."""

    __slots__ = ('temperature_c', 'growth_faces_array_m', 'state_error', 'deviation_terms',
                 '_growth_faces_m', '_offsets')

    def __init__(self, temperature_c: FloatArray, growth_faces_m: FloatArray,
                 state_error: str, deviation_terms: tuple[float, float, float]) -> None:
        self.temperature_c = temperature_c  #: the state it belongs to (the model's own array)
        self.growth_faces_array_m = growth_faces_m  #: growth at the cell faces [m]
        self.state_error = state_error      #: why the state is unfit to publish ('' = fit)
        #: the deviation the effects add: at x = 0 [m], per x [m/m], per x^2 [m/m^2]
        self.deviation_terms = deviation_terms
        self._growth_faces_m: list[float] | None = None
        self._offsets = 0

    def growth_faces_m(self) -> list[float] | FloatArray:
        """
        Return the growth at the faces for an offset [m].

        The state's first offset reads the array; from the second on, the
        floats of a list made once (an offset then costs no array calls). Where
        a state has one offset (an offline replay), no list is made.
        """
        self._offsets += 1
        if self._offsets == 1:
            return self.growth_faces_array_m
        if self._growth_faces_m is None:
            self._growth_faces_m = self.growth_faces_array_m.tolist()
        return self._growth_faces_m


class Twin:
    """
    Input checking, sample buffering and the model of the ``thermal_model`` node.

    Parameters
    ----------
    params
        Validated node parameters.
    machine
        The machine model; default: loaded from ``params.machine_file``.
    log
        ``log(level, text)`` with level ``'info'``, ``'warn'`` or ``'error'``;
        rate limiting is done here.
    checkpoint_path
        Where checkpoints are read and written (None: never).
    monotonic
        Clock of the log rate limiter [s].
    source
        Where the parameters came from (``'<file>: '``), prefixed to a
        :class:`ParameterError` of the model configuration (an unstable
        explicit step).

    """

    def __init__(self, params: TwinParams, machine: MachineModel | None = None, *,
                 log: Log | None = None, checkpoint_path: str | os.PathLike[str] | None = None,
                 monotonic: Callable[[], float] = time.monotonic, source: str = '',
                 clock: str = '') -> None:
        self.params = params
        #: the node clock the ages of inputs are told in ('simulated': sim time)
        self.clock_note = f' of {clock} time' if clock else ''
        #: the Kalman filter on the sensors and its residual monitor (None: observer off)
        self.observer: Observer | None = None
        self.monitor: ResidualMonitor | None = None
        self._taken: dict[str, float] = {}
        try:
            self._build(machine if machine is not None else load_machine(
                machine_path(params.machine_file)))
        except ParameterError as err:
            raise type(err)(f'{source}{err}') from None
        self._log_fn = log
        #: the rolling bag of the inputs (None: ``buffer_dir`` is '')
        self.buffer: InputBuffer | None = None
        if params.buffer_dir:
            topics = {params.joint_topic: JOINT_STATE_TYPE}
            topics.update({params.temperature_prefix + s: TEMPERATURE_TYPE
                           for s in params.sensors})
            try:
                self.buffer = InputBuffer(params.buffer_dir, topics,
                                          keep_s=params.buffer_keep_s,
                                          machine_file=str(machine_file_path(
                                              params.machine_file)))
            except (OSError, BagError) as err:
                raise ParameterError(f'{source}buffer_dir: {params.buffer_dir}: cannot write '
                                     f'the rolling bag there ({err})') from None
        self._monotonic = monotonic
        self._log_last: dict[str, tuple[float, int]] = {}
        self.inputs = {JOINT_INPUT: InputHealth(JOINT_INPUT)}
        for sensor in params.sensors:
            self.inputs[sensor] = InputHealth(sensor)
        self.checkpoint_path = None if checkpoint_path is None else Path(checkpoint_path)
        self.saved: Checkpoint | None = None
        self.checkpoint_error = ''      #: why the last checkpoint was not written ('' = ok)
        if self.checkpoint_path is not None and params.restore_checkpoint:
            self.saved = self._read_checkpoint()
        self.started = False
        self._cold_air = False  #: a cold start that waits for its first air reading
        self._anchor_start_s = 0.0
        self._air_sum = (0.0, 0)   #: sum and count of the air readings since a cold start
        self.x_m = 0.0
        self._anchor_t = 0.0
        self._anchor_x = 0.0
        self._pending_t: list[float] = []
        self._pending_x: list[float] = []
        self.resets = 0
        self.restored = 0
        self.state_origin = 'not started'
        #: one guard per controller-facing stream: the offset, the line's offset at ref
        self.guards = {name: OffsetGuard() for name in OUTPUT_GUARDED}
        self.output_health = {name: OutputHealth(name) for name in OUTPUT_GUARDED}
        self._apply_limits()
        for sensor in params.sensors:  # allowed by the data contract, but maybe a typo
            if sensor not in KNOWN_SENSORS:
                self._log('warn', f'{sensor}/unknown',
                          f'sensor {sensor!r} is not one of Table 6 ({", ".join(KNOWN_SENSORS)})'
                          ': its topic is monitored, the model neither uses nor predicts it')

    def _build(self, machine: MachineModel) -> None:
        """Build the effects, the model, the observer and the output geometry of a machine."""
        p = self.params
        faces = Grid.from_dx(machine.screw.length_m, p.dx_m).faces_m
        effects = LiveEffects(machine, faces)
        effects.check_sensors(p.sensors, 'sensors')
        self.machine = machine
        #: the machine file's effects, carried from update to update
        self.effects = effects
        self.model = ScrewModel(machine, solver=p.solver, dx_m=p.dx_m, dt_s=p.dt_s,
                                theta=p.theta, **effects.model_kwargs)  # type: ignore[arg-type]
        self.fingerprint = model_fingerprint(self.model)
        if p.observer != 'off':
            self._start_observer()
        self._targets_m = np.linspace(0.0, machine.screw.travel_m, COMPENSATION_POINTS)
        self._target_s_m = deviation_positions_m(machine, self._targets_m)
        self._targets_mean_m = float(np.mean(self._targets_m))
        centred = self._targets_m - self._targets_mean_m
        self._fit_weights = centred / (centred @ centred)
        #: screw coordinate of the deviation at axis position 0 (it moves with x one to one)
        self._s_at_x0 = float(deviation_positions_m(machine, 0.0))
        self._faces: list[float] = self.model.faces_m.tolist()
        self._view = None
        self._outputs = None

    def reload(self, machine: MachineModel) -> None:
        """
        Take a new machine file while running; the temperature field and the time go on.

        The effects carry what both files have (activities, lags); the
        observer keeps the field's covariance and starts the flux
        multipliers afresh at 1 (the new file's fluxes are the calibration).

        Raises
        ------
        ParameterError
            The new screw gives another grid, or its effects lack a sensor.

        """
        old_model, old_effects, old_observer = self.model, self.effects, self.observer
        before = dict(vars(self))  # all that _build sets, whatever it sets
        faces = Grid.from_dx(machine.screw.length_m, self.params.dx_m).faces_m
        if faces.shape != old_model.faces_m.shape or not np.allclose(faces, old_model.faces_m):
            raise ParameterError(
                f'machine_file: the new screw has {faces.size - 1} cells of '
                f'{machine.screw.length_m / (faces.size - 1) * 1e3:g} mm, the running model '
                f'{old_model.s_m.size}: the state cannot go on (restart the node)')
        try:
            self._build(machine)
        except BaseException:
            vars(self).update(before)
            self._view = self._outputs = None
            raise
        self.model.reset(old_model.temperature_c, time_s=old_model.time_s)
        self.model.initial_c = old_model.initial_c
        self.effects.restore(old_effects.state())
        if self.observer is not None and old_observer is not None:
            self.observer.restore(old_observer.state())
            self.observer.flux[:] = 1.0
            fluxes = self.observer.flux_index
            initial = self.observer.initial_covariance()
            self.observer.covariance[fluxes, :] = initial[fluxes, :]
            self.observer.covariance[:, fluxes] = initial[:, fluxes]
        self._apply_limits()
        self.state_origin += f'; machine file {machine.name!r} taken at {self.model.time_s:.3f} s'

    def _start_observer(self) -> None:
        """Build the filter and the monitor; with fluxes, the heat takes their multipliers."""
        p = self.params
        sensors = [s for s in SENSORS if s in p.sensors]
        extra = self.model.extra_heat_fn
        obs = self.observer = Observer(self.model, sensors, self.effects.lags(sensors),
                                       ObserverSettings(mode=p.observer),
                                       extra_heat=extra is not None)
        self.monitor = ResidualMonitor(obs, window_s=p.monitor_window_s,
                                       hold_s=p.monitor_hold_s, threshold=p.monitor_nis)
        if obs.settings.fluxes:
            base = self.model.heat_scale

            def scaled(temperature_c: FloatArray, dt_s: float, nut: FloatArray
                       ) -> tuple[float, float, float]:
                s = (1.0, 1.0, 1.0) if base is None else base(temperature_c, dt_s, nut)
                f = obs.flux
                return s[0] * float(f[0]), s[1] * float(f[1]), s[2] * float(f[2])

            self.model.heat_scale = scaled
            if extra is not None:
                base_extra = extra
                self.model.extra_heat_fn = lambda ta, tb: float(obs.flux[3]) * base_extra(ta, tb)

    def _apply_limits(self) -> None:
        """Set what follows from the parameters' limits (at start and on reconfigure)."""
        p = self.params
        travel = self.machine.screw.travel_m
        self._x_lo, self._x_hi = -p.travel_margin_m, travel + p.travel_margin_m
        limits = GuardLimits(p.max_offset_m, p.max_offset_rate_m_per_s,
                             p.min_temperature_c, p.max_temperature_c)
        for guard in self.guards.values():
            guard.limits = limits
        self._view: _StateView | None = None      # its state_error depends on the limits
        self._outputs: tuple[tuple[Any, ...], Outputs] | None = None

    def reconfigure(self, params: TwinParams) -> None:
        """
        Take new parameters while running; only the :data:`DYNAMIC_PARAMS` may differ.

        Raises
        ------
        ParameterError
            Another parameter differs (it fixes the model or the topics).

        """
        fixed = [f.name for f in dataclasses.fields(params) if f.name not in DYNAMIC_PARAMS
                 and getattr(params, f.name) != getattr(self.params, f.name)]
        if fixed:
            raise ParameterError(f'{fixed[0]}: cannot change while running (restart the node)')
        if params.machine_file != self.params.machine_file:
            try:
                machine = load_machine(machine_path(params.machine_file))
            except OSError as err:
                raise ParameterError(f'machine_file: {err}') from None
            self.reload(machine)
            if self.buffer is not None:
                self.buffer.machine_file = str(machine_file_path(params.machine_file))
        self.params = params
        if self.monitor is not None:
            self.monitor.window_s = params.monitor_window_s
            self.monitor.hold_s = params.monitor_hold_s
            self.monitor.threshold = params.monitor_nis
        self._apply_limits()

    # -- logging --------------------------------------------------------------------

    def _log(self, level: str, key: str, text: str) -> None:
        """Log ``text`` at most once per ``log_period_s`` for ``key``."""
        if self._log_fn is None:
            return
        now = self._monotonic()
        last, suppressed = self._log_last.get(key, (-math.inf, 0))
        if now - last < self.params.log_period_s:
            self._log_last[key] = (last, suppressed + 1)
            return
        if suppressed:
            text += f' ({suppressed} more like it since the last report)'
        self._log_last[key] = (now, 0)
        self._log_fn(level, text)

    def _reject(self, health: InputHealth, reason: str, text: str) -> Verdict:
        health.rejected[reason] = health.rejected.get(reason, 0) + 1
        health.last_reason = f'{reason}: {text}'
        self._log('warn', f'{health.name}/{reason}', f'{health.name}: rejected: {text}')
        return Verdict(False, reason)

    # -- inputs ---------------------------------------------------------------------

    def on_joint_state_cdr(self, data: bytes | memoryview, receive_s: float) -> Verdict:
        """Check and buffer one serialised ``sensor_msgs/JointState``."""
        health = self.inputs[JOINT_INPUT]
        if self.buffer is not None:
            self.buffer.add(self.params.joint_topic, int(receive_s * 1e9), data)
        try:
            decoded = decode_joint_state(data, self.params.joint_name)
        except (ValueError, struct.error) as err:
            return self._reject(health, 'undecodable', f'cannot decode JointState: {err}')
        if decoded is None:
            return self._reject(health, 'no_joint',
                                f'JointState has no joint named {self.params.joint_name!r}')
        sec, nanosec, position, _ = decoded
        return self.on_joint_sample(sec + nanosec * 1e-9, position, receive_s)

    def on_joint_sample(self, stamp_s: float, x_m: float, receive_s: float) -> Verdict:
        """Check and buffer one axis sample (header.stamp [s], position x [m])."""
        health = self.inputs[JOINT_INPUT]
        if not (math.isfinite(x_m) and math.isfinite(stamp_s)):
            return self._reject(health, 'non_finite', f'position {x_m} m is not finite')
        if not self._x_lo <= x_m <= self._x_hi:
            return self._reject(health, 'outside_travel',
                                f'position {x_m:g} m is outside the travel 0..'
                                f'{self.machine.screw.travel_m:g} m')
        if not self.started:
            self._restart(stamp_s, x_m, 'start')
        else:
            last_t = self._pending_t[-1] if self._pending_t else self._anchor_t
            step = stamp_s - last_t
            if step <= 0.0 and -step <= self.params.max_backward_jump_s:
                reason = 'duplicate_stamp' if step == 0.0 else 'stamp_backwards'
                return self._reject(health, reason, f'stamp {stamp_s:.6f} s is not after the '
                                    f'previous one ({last_t:.6f} s)')
            if step < 0.0 or step > self.params.max_forward_jump_s:
                direction = 'back' if step < 0.0 else 'forward'
                health.rejected['clock_jump'] = health.rejected.get('clock_jump', 0) + 1
                self._restart(stamp_s, x_m, f'clock jump {direction} by {abs(step):.3f} s')
            elif step > self.params.max_gap_s:
                health.rejected['gap'] = health.rejected.get('gap', 0) + 1
                self._log('warn', f'{JOINT_INPUT}/gap',
                          f'{JOINT_INPUT}: gap of {step:.3f} s between axis samples; the nut '
                          f'is taken to rest at x = {self.x_m:g} m over it')
                self.update()
                self._advance_resting(stamp_s)
                self._anchor_t, self._anchor_x = stamp_s, x_m
            else:
                self._pending_t.append(stamp_s)
                self._pending_x.append(x_m)
                if len(self._pending_t) >= MAX_PENDING:
                    self.update()
        self.x_m = x_m
        health.accepted += 1
        health.last_receive_s = receive_s
        health.last_stamp_s = stamp_s
        health.last_value = x_m
        return ACCEPTED

    def on_temperature_cdr(self, sensor: str, data: bytes | memoryview,
                           receive_s: float) -> Verdict:
        """Check and store one serialised ``sensor_msgs/Temperature`` of a sensor topic."""
        health = self.inputs[sensor]
        if self.buffer is not None:
            self.buffer.add(self.params.temperature_prefix + sensor, int(receive_s * 1e9), data)
        try:
            sec, nanosec, frame_id, value, variance = decode_temperature(data)
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            return self._reject(health, 'undecodable', f'cannot decode Temperature: {err}')
        return self.on_temperature(sensor, frame_id, sec + nanosec * 1e-9, value, receive_s,
                                   variance)

    def on_temperature(self, sensor: str, frame_id: str, stamp_s: float, value_c: float,
                       receive_s: float, variance_c2: float = 0.0) -> Verdict:
        """Check and store one temperature of ``sensor`` (the topic's sensor name)."""
        health = self.inputs[sensor]
        p = self.params
        if frame_id != sensor:
            return self._reject(health, 'unknown_frame_id',
                                f'frame_id {frame_id!r} on the topic of sensor {sensor!r}')
        if not math.isfinite(value_c):
            return self._reject(health, 'non_finite', f'temperature {value_c} is not finite')
        if not p.min_temperature_c <= value_c <= p.max_temperature_c:
            return self._reject(health, 'out_of_range',
                                f'temperature {value_c:g} degC is outside '
                                f'{p.min_temperature_c:g}..{p.max_temperature_c:g} degC')
        last = health.last_stamp_s
        if last is not None and stamp_s <= last and last - stamp_s <= p.max_backward_jump_s:
            reason = 'duplicate_stamp' if stamp_s == last else 'stamp_backwards'
            return self._reject(health, reason, f'stamp {stamp_s:.6f} s is not after the '
                                f'previous one ({last:.6f} s)')
        health.accepted += 1
        health.last_receive_s = receive_s
        health.last_stamp_s = stamp_s
        health.last_value = value_c
        if self._cold_air and sensor in p.ambient_sensors and self.started:
            self._take_air(value_c, stamp_s)
        health.last_variance = variance_c2 if variance_c2 > 0.0 and math.isfinite(
            variance_c2) else 0.0
        return ACCEPTED

    def note_sequence(self, name: str, sequence: int | None) -> None:
        """
        Count messages missed on input ``name`` from the publisher's sequence number.

        DDS drops the oldest message when a subscriber's queue is full and
        says nothing; the publication sequence number (rmw message info) shows
        the gap. A number not after the previous one (a second publisher, a
        restarted one) restarts the count rather than guessing.
        """
        if sequence is None or sequence <= 0:
            return
        health = self.inputs[name]
        last = health.last_sequence
        if last is not None and sequence == last + 1:  # the usual case: none missed
            health.last_sequence = sequence
            return
        gap = missed(last, sequence)
        if gap:
            health.lost += gap
            self._log('warn', f'{name}/lost', f'{name}: {gap} messages lost '
                      f'(sequence {last} -> {sequence}); {health.lost} in all')
        health.last_sequence = sequence

    # -- model ----------------------------------------------------------------------

    def ambient_c(self) -> float:
        """Boundary temperature: mean of the ambient sensors heard from, else the machine's."""
        values = [self.inputs[s].last_value for s in self.params.ambient_sensors
                  if self.inputs[s].accepted]
        return sum(values) / len(values) if values else self.machine.ambient_c  # np.mean's

    def _advance(self, trajectory: Trajectory, t_end_s: float) -> None:
        """Advance the model and its effects along ``trajectory`` to ``t_end_s``."""
        readings = {s: self.inputs[s].last_value for s in self.effects.needs()
                    if s in self.inputs and self.inputs[s].accepted}
        self.effects.advance(self.model, trajectory, t_end_s, self.ambient_c(), readings)
        if self.observer is not None:
            self._assimilate(trajectory)

    def _assimilate(self, trajectory: Trajectory) -> None:
        """
        Carry the filter to the model time and correct the model with the new readings.

        The nut sensor is predicted where the nut was at the reading's stamp
        (the nut moves ~0.1 m in a second), from the field at the model time.
        """
        obs = self.observer
        assert obs is not None and self.monitor is not None
        x_end = float(trajectory.x_m[-1])
        obs.predict(x_end)
        amb = self.ambient_c()
        readings, rises = {}, {}
        new = []
        for name in obs.sensors:
            stamp = self.inputs[name].last_stamp_s
            if self.inputs[name].accepted and stamp is not None \
                    and stamp > self._taken.get(name, -math.inf):
                new.append(name)
        if not new:  # the signatures must still follow the span
            self.monitor.add(self.model.time_s, (), {})
            return
        x_nut = x_end
        if 'nut' in new:
            x_nut = float(np.interp(self.inputs['nut'].last_stamp_s, trajectory.t_s,
                                    trajectory.x_m))
        shafts = self.model.sensors_c(x_nut)
        for name in new:
            health = self.inputs[name]
            stamp = health.last_stamp_s
            assert stamp is not None
            predicted = self.effects.sensor_c(name, self.model.time_s, shafts[name], amb)
            readings[name] = Reading(health.last_value, predicted, health.last_variance)
            rises[name] = predicted - amb
            self._taken[name] = stamp
        corr = obs.update(self.model.time_s, readings, x_nut)
        self.model.temperature_c = self.model.temperature_c + corr.field_k
        for name, shift in corr.lag_k.items():
            self.effects.shift_lag(name, shift)
        for flag in self.monitor.add(self.model.time_s, corr.innovations, rises):
            self._log('warn', f'monitor/{flag.sensor}', f'residual monitor: {flag.text()}')
            self._keep_inputs(flag)

    def _keep_inputs(self, flag: Flag) -> None:
        """Keep the buffered inputs as a data set for ``close-loop`` (when buffering)."""
        if self.buffer is None:
            return
        base = f'flagged_{time.strftime("%Y%m%dT%H%M%S", time.gmtime(flag.flagged_s))}_' \
            f'{flag.sensor}'
        taken = {path.name for path in self.buffer.root.iterdir()}
        name, k = base, 0
        while name in taken:  # two flags in one second: _1, _2, ...
            k += 1
            name = f'{base}_{k}'
        try:
            path = self.buffer.keep(name, 'thermal_model inputs up to a flag of the residual '
                                    f'monitor: {flag.text()}')
        except (OSError, BagError) as err:
            self._log('error', 'buffer/keep', f'cannot keep the inputs as {name}: {err}')
            return
        self._log('warn', 'buffer/keep', f'inputs of the last '
                  f'{self.params.buffer_keep_s / 3600.0:g} h kept as the data set {path}')

    def close(self) -> None:
        """Close the input buffer (its rolling bag stays readable)."""
        if self.buffer is not None:
            self.buffer.close()

    def _advance_resting(self, t_end_s: float) -> None:
        t0 = self.model.time_s
        self._advance(Trajectory(np.array([t0]), np.array([self._anchor_x])), t_end_s)

    def _checkpoint_fits(self, stamp_s: float) -> bool:
        saved = self.saved
        return (saved is not None and saved.fingerprint == self.fingerprint
                and 0.0 <= stamp_s - saved.time_s <= self.params.checkpoint_max_age_s)

    def _restart(self, stamp_s: float, x_m: float, why: str) -> None:
        """(Re)start the model at ``stamp_s``: from the checkpoint if it fits, else cold."""
        self._pending_t.clear()
        self._pending_x.clear()
        self._cold_air = False
        saved = self.saved
        if self._checkpoint_fits(stamp_s):
            assert saved is not None
            self.model.reset(saved.temperature_c, time_s=saved.time_s)
            self.effects.restore(saved.effects)
            self._restart_observer(saved.observer)
            self._anchor_x = saved.x_m
            downtime = stamp_s - saved.time_s
            if downtime <= self.params.restart_bridge_s:  # a quick restart: straight on
                self._advance(Trajectory(np.array([saved.time_s, stamp_s]),
                                         np.array([saved.x_m, x_m])), stamp_s)
                since = 'nut moved straight on since'
            else:
                self._advance_resting(stamp_s)
                since = 'nut resting since'
            self.restored += 1
            self.state_origin = (f'checkpoint of stamp {saved.time_s:.3f} s '
                                 f'({downtime:.1f} s before, {since})')
        else:
            self._cold_start(stamp_s)
        if self.started:
            self.resets += 1
        for guard in self.guards.values():
            guard.reset()
        self.started = True
        self._anchor_t, self._anchor_x = stamp_s, x_m
        if self._log_fn is not None:
            self._log_fn('info' if why == 'start' else 'warn',
                         f'{why}: model starts at stamp {stamp_s:.3f} s from the '
                         f'{self.state_origin}')

    def _cold_start(self, stamp_s: float) -> None:
        """
        Start from the cold machine: uniform at the air (or the machine file's ``initial_c``).

        Growth is counted from this field. Over the first
        :data:`COLD_AIR_WAIT_S`, field and reference follow the mean of the air
        readings (the screw has not warmed in that time; one quantised
        reading is 0.05 K off, 0.6 um of growth over a metre).
        """
        self._anchor_start_s = stamp_s
        self.effects.restore(None)
        self._restart_observer(None)
        self._cold_air = self.machine.initial_c is None
        self._air_sum = (0.0, 0)
        self._start_at(self.machine.initial_temperature_c, stamp_s)
        if self._cold_air:
            for name in self.params.ambient_sensors:
                health = self.inputs[name]
                if health.accepted and health.last_stamp_s is not None \
                        and abs(health.last_stamp_s - stamp_s) <= COLD_AIR_WAIT_S:
                    self._take_air(health.last_value, stamp_s)

    def _take_air(self, value_c: float, stamp_s: float) -> None:
        """Move the cold field and its reference to the mean air reading since the start."""
        if max(stamp_s, self.model.time_s) - self._anchor_start_s > COLD_AIR_WAIT_S:
            self._cold_air = False  # by either clock (a sensor's may lag the axis's)
            return
        total, count = self._air_sum
        self._air_sum = (total + value_c, count + 1)
        shift = (total + value_c) / (count + 1) - self.model.initial_c
        self.model.initial_c += shift
        self.model.temperature_c = self.model.temperature_c + shift
        self.state_origin = f'initial state ({self.model.initial_c:g} degC, the air)'

    def _start_at(self, temperature_c: float, stamp_s: float) -> None:
        self.model.initial_c = temperature_c
        self.model.reset(time_s=stamp_s)
        self._view = None
        self.state_origin = f'initial state ({temperature_c:g} degC)'

    def _restart_observer(self, state: Mapping[str, Any] | None) -> None:
        if self.observer is None or self.monitor is None:
            return
        self.observer.restore(state)
        self.monitor.clear()
        # readings of before the restart are not news to the new state
        self._taken = {name: self.inputs[name].last_stamp_s for name in self.observer.sensors
                       if self.inputs[name].last_stamp_s is not None}

    def update(self, min_span_s: float = 0.0) -> bool:
        """
        Advance the model through the buffered axis samples; True if it moved on.

        With ``min_span_s`` it waits (returns False) until the samples span at
        least that much stamp time, or ``STEP_SAMPLES`` of them are buffered:
        the node steps every ``min_step_s``, since the screw's thermal time
        constants are minutes, but not over so many samples that the step
        holds up the offsets of the JointStates arriving meanwhile.
        """
        if not self._pending_t or (len(self._pending_t) < STEP_SAMPLES
                                   and self._pending_t[-1] - self._anchor_t < min_span_s):
            return False
        t = np.array([self._anchor_t, *self._pending_t])
        x = np.array([self._anchor_x, *self._pending_x])
        self._pending_t.clear()
        self._pending_x.clear()
        self._advance(Trajectory(t, x), float(t[-1]))
        self._anchor_t, self._anchor_x = float(t[-1]), float(x[-1])
        return True

    # -- outputs --------------------------------------------------------------------

    def state_view(self) -> _StateView:
        """Return what the offsets of the current model state need (computed once per state)."""
        temperature = self.model.temperature_c  # the model replaces it on every change
        view = self._view
        if view is None or view.temperature_c is not temperature:
            faces = self.model.growth_faces_m()
            view = self._view = _StateView(
                temperature, faces,
                self.guards['offset'].state_error(temperature), self.effects.deviation_terms())
        return view

    def offset_m(self, x_m: float | None = None) -> float:
        """Positioning offset at axis position x (default: the latest) [m]."""
        x = self.x_m if x_m is None else x_m
        view = self.state_view()
        lever, slope, bend = view.deviation_terms
        return float(interp(self._s_at_x0 + x, self._faces, view.growth_faces_m())
                     + lever + (slope + bend * x) * x)

    def compensation(self) -> FloatArray:
        """Straight-line fit of the deviation over the travel: offset at ref, slope, ref."""
        ref = self.params.reference_position_m
        dev = np.interp(self._target_s_m, self.model.faces_m,
                        self.state_view().growth_faces_array_m
                        ) + self.effects.deviation_extra_m(self._targets_m)
        # least squares in closed form (np.polyfit's result, a tenth of its cost): the
        # slope is dev's projection on the centred targets, which do not depend on ref
        slope = float(self._fit_weights @ dev)
        return np.array([float(np.mean(dev)) - slope * (self._targets_mean_m - ref), slope, ref])

    def outputs(self, *, guard_offset: bool = True) -> Outputs | None:
        """
        Return the outputs at the model time (None before the first axis sample).

        The offset (when ``guard_offset``; else it is None) and the linear
        compensation are what the guard lets through: bounded, or None when
        the model state is not finite or implausible. Until the model moves
        on, every call returns the same object (the guard sees each state once).
        """
        if not self.started:
            return None
        x = self._anchor_x
        key = (self.model.time_s, x, guard_offset)
        cached = self._outputs
        if (cached is not None and cached[0][0] is self.model.temperature_c
                and cached[0][1:] == key):
            return cached[1]
        out = Outputs(self.model.time_s, x, self.model.temperature_c.copy(),
                      growth_at_m(self.state_view().growth_faces_array_m, self.model.faces_m,
                                  self.model.s_m),
                      self.safe_offset(self.offset_m(x)) if guard_offset else None,
                      self.safe_compensation(self.compensation()),
                      self.predicted_sensors_c(x), self.flux_estimates())
        self._outputs = ((self.model.temperature_c, *key), out)
        return out

    def flux_estimates(self) -> FloatArray | None:
        """Return the observer's x1..x3 and their sd [W/m^2] (None: not estimated)."""
        obs = self.observer
        if obs is None or not obs.settings.fluxes:
            return None
        filed = np.array([getattr(self.machine.boundary, k) for k in FLUXES])
        sd = obs.flux_sd()
        out = [filed * obs.flux[:3], filed * sd[:3]]
        if obs.multipliers > 3:  # the effects' heat: its multiplier
            out.append(np.array([obs.flux[3], sd[3]]))
        return np.concatenate(out)

    def predicted_sensors_c(self, x_m: float) -> dict[str, float]:
        """Return what the sensors should read now (``sensor_lag`` applied) [degC]."""
        amb = self.ambient_c()
        return {name: self.effects.sensor_c(name, self.model.time_s, shaft, amb)
                for name, shaft in self.model.sensors_c(x_m).items()}

    def _guard_time_s(self) -> float:
        last = self.inputs[JOINT_INPUT].last_stamp_s
        return self.model.time_s if last is None else last

    def _guarded(self, name: str, value_m: float, limited: str = '') -> float | None:
        verdict: GuardVerdict = self.guards[name].check(
            self._guard_time_s(), value_m, state_error=self.state_view().state_error)
        if limited and verdict.value_m is not None:
            reason = limited if verdict.level == 'ok' else f'{verdict.reason}; {limited}'
            verdict = GuardVerdict(verdict.value_m, 'warn', reason)
        health = self.output_health[name]
        health.last_level = verdict.level
        if _GUARD_RANK[verdict.level] > _GUARD_RANK[health.worst_since_report]:
            health.worst_since_report = verdict.level
        if verdict.value_m is None:
            health.withheld += 1
            health.last_reason = verdict.reason
            self._log('error', f'{name}/withheld', f'{name} withheld: {verdict.reason}')
            return None
        if verdict.level == 'warn':
            health.limited += 1
            health.last_reason = verdict.reason
            self._log('warn', f'{name}/limited', f'{name} limited: {verdict.reason}')
        health.published += 1
        health.last_value_m = verdict.value_m
        return verdict.value_m

    def safe_offset(self, offset_m: float | None = None) -> float | None:
        """Offset to publish (default: at the latest position), or None: publish none."""
        return self._guarded('offset', self.offset_m() if offset_m is None else offset_m)

    def safe_compensation(self, line: FloatArray) -> FloatArray | None:
        """
        Bound the straight-line compensation ``[offset_at_ref, slope, ref]``.

        The line is scaled down so that it stays within ``max_offset_m`` over
        the travel, and its offset at the reference is slew-limited like the
        offset; None when the model state is bad.
        """
        offset, slope, ref = (float(v) for v in line)
        ends = [abs(offset + slope * (x - ref)) for x in (0.0, self.machine.screw.travel_m)]
        largest = max(ends)
        if math.isfinite(largest) and largest > self.params.max_offset_m:
            scale = self.params.max_offset_m / largest
            offset, slope = offset * scale, slope * scale
        else:
            scale = 1.0
        value = self._guarded(
            'linear_compensation', offset if math.isfinite(largest) else math.nan,
            f'line scaled by {scale:.3g} to stay within {self.params.max_offset_m * 1e6:g} um '
            'over the travel' if scale < 1.0 else '')
        return None if value is None else np.array([value, slope, ref])

    # -- health ---------------------------------------------------------------------

    def diagnostics(self, now_s: float, prefix: str = 'thermal_model') -> list[DiagStatus]:
        """Per-input health and model state at node time ``now_s`` [s]."""
        out = []
        joint_limit = self.params.joint_stale_s
        temperature_limit = self.params.temperature_stale_s
        for health in self.inputs.values():
            limit = joint_limit if health.name == JOINT_INPUT else temperature_limit
            age = None if health.last_receive_s is None else now_s - health.last_receive_s
            if age is not None and age < 0.0:  # the node clock jumped back (bag loop)
                health.last_receive_s, age = now_s, 0.0
            stale = age is None or age > limit
            if stale and health.stale is False:
                health.went_stale = True
                self._log('warn', f'{health.name}/stale',
                          f'{health.name}: stale, no message for {age:.1f} s{self.clock_note}')
            elif not stale and health.stale and health.went_stale:
                self._log('info', f'{health.name}/fresh', f'{health.name}: receiving again')
            health.stale = stale
            rejected = health.rejected_total
            new_rejects = rejected - health.reported_rejected
            health.reported_rejected = rejected
            new_lost = health.lost - health.reported_lost
            health.reported_lost = health.lost
            if stale:
                level = STALE
                message = 'no message yet' if age is None else \
                    f'stale: last {age:.1f} s{self.clock_note} ago'
            elif new_rejects:
                level, message = WARN, f'{new_rejects} rejected, last: {health.last_reason}'
            elif new_lost:
                level, message = WARN, f'{new_lost} messages lost (sequence gaps)'
            else:
                level, message = OK, 'ok'
            values: tuple[tuple[str, str], ...] = (
                ('accepted', str(health.accepted)), ('lost', str(health.lost)),
                ('rejected', str(rejected)))
            if health.rejected:
                values += tuple((f'rejected_{k}', str(v))
                                for k, v in sorted(health.rejected.items()))
            values += (('last_value', f'{health.last_value:.6g}'),
                       ('age_s', 'never' if age is None else f'{age:.3f}'))
            out.append(DiagStatus(level, f'{prefix}: input {health.name}', message, values))
        out.extend(self._output_statuses(now_s, prefix))
        model = self.model
        level = OK if self.started else STALE
        message = 'running' if self.started else 'waiting for the first axis sample'
        if self.checkpoint_error:
            level, message = max(level, WARN), f'{message}; {self.checkpoint_error}'
        out.append(DiagStatus(level, f'{prefix}: model', message, (
            ('model_time_s', f'{model.time_s:.3f}'),
            ('state_origin', self.state_origin),
            ('resets', str(self.resets)),
            ('restored_from_checkpoint', str(self.restored)),
            ('max_temperature_c', f'{float(model.temperature_c.max()):.4f}'),
            ('offset_m', f'{self.offset_m():.9f}' if self.started else 'nan'),
            ('ambient_c', f'{self.ambient_c():.3f}'),
            ('solver', model.solver), ('cells', str(model.s_m.size)),
            ('cell_size_m', f'{model.dx_m:.9g}'),
            ('checkpoint', self.checkpoint_error or 'ok'))))
        if self.observer is not None:
            out.append(self._observer_status(prefix))
        return out

    def _observer_status(self, prefix: str) -> DiagStatus:
        """Return the filter's fluxes (when estimated) and the monitor: WARN per finding."""
        obs, monitor = self.observer, self.monitor
        assert obs is not None and monitor is not None
        values: tuple[tuple[str, str], ...] = (('mode', obs.settings.mode),)
        estimates = self.flux_estimates()
        if estimates is not None:
            values += tuple((k, f'{v:.6g}') for k, v in zip(FLUXES, estimates[:3]))
            values += tuple((f'{k}_sd', f'{v:.3g}') for k, v in zip(FLUXES, estimates[3:6]))
            if estimates.size > 6:
                values += (('effects_heat_multiplier', f'{estimates[6]:.4g}'),
                           ('effects_heat_multiplier_sd', f'{estimates[7]:.3g}'))
        for sensor in obs.sensors:
            nis, rms, _ = monitor.window(sensor)
            values += ((f'{sensor}_window_nis', f'{nis:.3g}'),
                       (f'{sensor}_window_rms_k', f'{rms:.3g}'))
        values += (('flags', str(len(monitor.history))),
                   ('last_flag', monitor.history[-1].text() if monitor.history else 'none'))
        if monitor.flags:
            return DiagStatus(WARN, f'{prefix}: observer', '; '.join(
                f.text() for f in monitor.flags.values()), values)
        return DiagStatus(OK, f'{prefix}: observer', 'innovations consistent with the noise',
                          values)

    def _output_statuses(self, now_s: float, prefix: str) -> list[DiagStatus]:
        """One status per guarded output: ERROR withheld, WARN limited, STALE held."""
        joint = self.inputs[JOINT_INPUT]
        out = []
        for health in self.output_health.values():
            worst, health.worst_since_report = health.worst_since_report, 'ok'
            if health.last_level == 'error' or worst == 'error':
                level, message = ERROR, f'withheld: {health.last_reason}'
            elif worst == 'warn':
                level, message = WARN, f'limited: {health.last_reason}'
            elif not health.published:
                level, message = STALE, 'nothing published yet'
            elif health.name == 'offset' and joint.stale:
                age = now_s - (joint.last_receive_s or now_s)
                level = STALE
                message = (f'held at {health.last_value_m * 1e6:.3f} um: no JointState for '
                           f'{age:.1f} s')
            else:
                level, message = OK, 'ok'
            out.append(DiagStatus(level, f'{prefix}: output {health.name}', message, (
                ('published', str(health.published)),
                ('limited', str(health.limited)),
                ('withheld', str(health.withheld)),
                ('last_published_m', f'{health.last_value_m:.9f}'),
                ('max_offset_m', f'{self.params.max_offset_m:.9g}'),
                ('max_offset_rate_m_per_s', f'{self.params.max_offset_rate_m_per_s:.9g}'))))
        return out

    # -- checkpoints ----------------------------------------------------------------

    def checkpoint(self, wall_s: float | None = None) -> Checkpoint | None:
        """Return the state to save (None before the first axis sample)."""
        if not self.started:
            return None
        self.update()
        return Checkpoint(self.model.time_s, self._anchor_x, self.model.temperature_c.copy(),
                          self.fingerprint, time.time() if wall_s is None else wall_s,
                          self.effects.state(),
                          {} if self.observer is None else self.observer.state())

    def save(self) -> Checkpoint | None:
        """Write the checkpoint file (if configured and started); return what was saved."""
        ckpt = self.checkpoint()
        if ckpt is None or self.checkpoint_path is None:
            return None
        try:
            save_checkpoint(self.checkpoint_path, ckpt)
        except OSError as err:
            self.checkpoint_error = f'cannot write checkpoint {self.checkpoint_path}: {err}'
            self._log('error', 'checkpoint/write', f'{self.checkpoint_error}; the model runs on')
            raise
        self.checkpoint_error = ''
        self.saved = ckpt
        return ckpt

    def _read_checkpoint(self) -> Checkpoint | None:
        assert self.checkpoint_path is not None
        try:
            ckpt = load_checkpoint(self.checkpoint_path)
        except FileNotFoundError:
            return None
        except (ValueError, OSError) as err:
            self._log('warn', 'checkpoint', f'checkpoint ignored: {err}')
            return None
        if (ckpt.fingerprint != self.fingerprint
                or ckpt.temperature_c.shape != self.model.s_m.shape):
            self._log('warn', 'checkpoint', f'checkpoint {self.checkpoint_path} ignored: it '
                      'belongs to another machine or model configuration')
            return None
        return ckpt


def interp(x: float, xp: list[float], fp: list[float] | FloatArray) -> float:
    """
    ``np.interp`` of one value, with its arithmetic, on lists (no array overhead).

    ``xp`` increasing; below and above it the end values of ``fp``, which may
    also be an array (the two values used are taken as floats).
    """
    if x != x:  # NaN
        return x
    j = bisect_right(xp, x) - 1
    if j < 0:
        return float(fp[0])
    if j == len(xp) - 1 or xp[j] == x:  # at or above the last point, or on a point
        return float(fp[j])
    f0, f1 = float(fp[j]), float(fp[j + 1])
    slope = (f1 - f0) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + f0
    if y != y:  # as numpy: try from the other end, then the flat value
        y = slope * (x - xp[j + 1]) + f1
        if y != y and f0 == f1:
            y = f0
    return y


def predicted_sensors() -> tuple[str, ...]:
    """Sensors the model predicts (the others are inputs or not modelled)."""
    return SENSORS
