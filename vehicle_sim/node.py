"""The simulator as a node on the bus, without a clock: integrate to a time, emit due frames.

:class:`SimNode` owns the vehicle, the scene, the sensors, the driver, the HMI,
the actuator interface and the truth recorder. It integrates at a fixed step
(1 ms default); every frame it sends is due on that grid at its DBC cycle time,
with a small fixed offset per frame so they do not all leave in the same
millisecond. Actuator frames from the ECU take effect from the next step,
through :class:`vehicle_sim.actuators.ActuatorInterface`, which supervises them
and falls back to idle when they are lost or invalid.

Two clocks: simulated time (the integration grid) and the *supervision clock*
of what the node receives. They are the same in SIL. In real time the runner
passes a supervision clock that does not count time this process was held up,
so a late wake-up that integrates many steps at once does not time out the
ECU's frames that could not have arrived meanwhile (see :mod:`acc_ecu.node`).
"""

from __future__ import annotations

import math

import can
import numpy as np

from dbc import Network
from vehicle_sim.actuators import FRAMES as ACTUATOR_FRAMES
from vehicle_sim.actuators import ActuatorInterface
from vehicle_sim.driver import Driver, TakeOver
from vehicle_sim.hmi import Hmi
from vehicle_sim.scenario import Scenario
from vehicle_sim.sensors import CAMERA_SLOTS, RADAR_SLOTS, Sensors
from vehicle_sim.truth import TruthRecorder
from vehicle_sim.vehicle import Command, DeadTime, Vehicle, VehicleParams, VehicleState
from vehicle_sim.world import CAR_WIDTH_M, target_trajectories

RADAR_FRAMES = tuple(f"RADAR_OBJ_{k + 1}" for k in range(RADAR_SLOTS))
CAMERA_FRAMES = tuple(f"CAMERA_OBJ_{k + 1}" for k in range(CAMERA_SLOTS))
# Each frame's offset within its cycle, in ms, so the frames of one cycle do not all leave at once.
SCHEDULE = {"VEHICLE_STATE": 0, "WHEEL_SPEEDS": 1, "DRIVER_INPUTS": 2,
            **{n: 3 + k for k, n in enumerate(RADAR_FRAMES)}, **{n: 7 + k for k, n in enumerate(CAMERA_FRAMES)}}


class SimNode:
    def __init__(self, network: Network, scenario: Scenario, vehicle: VehicleParams,
                 dt_s: float = 0.001, record_dt_s: float = 0.01):
        self.network, self.scenario, self.dt_s = network, scenario, dt_s
        self.n_steps = int(round(scenario.duration_s / dt_s))
        self.vehicle = Vehicle(vehicle, dt_s)
        self.powertrain_delay = DeadTime(vehicle.powertrain_delay_s, dt_s, vehicle.throttle_v_closed)
        self.state = VehicleState(v_mps=scenario.ego.initial_speed_mps)
        self.traj = target_trajectories(scenario, dt_s, self.n_steps + 1)
        self.sensors = Sensors(scenario.noise, scenario.seed, scenario.sensor_noise)
        self.driver = Driver(scenario)
        self.takeover = TakeOver(scenario.takeover, vehicle)
        self._pedal_events = any(e.action in ("brake_pedal", "accel_pedal") for e in scenario.driver_events)
        self.actuators = ActuatorInterface(network, vehicle.actuators, vehicle.throttle_v_closed)
        self.hmi = Hmi(network, vehicle.actuators.supervision)
        self._ids = {network.frame_id(n): n for n in (*ACTUATOR_FRAMES, "ACC_STATUS")}
        self.tx = {node: network.transmitter(node) for node in ("CHASSIS", "HMI", "RADAR", "CAMERA")}
        self.sender = {n: network.message(n).senders[0] for n in SCHEDULE}
        self._own_ids = frozenset(network.frame_id(n) for n in SCHEDULE)
        self.id_conflicts = 0  # frames on our own ids from another sender (a replay, a spoofer)
        ms = dt_s * 1000.0
        cycle = {n: max(1, int(round(network.cycle_time_s(n) / dt_s))) for n in SCHEDULE}
        offset = {n: int(round(off / ms)) for n, off in SCHEDULE.items()}
        # The send pattern repeats every lcm of the cycles: look it up instead of testing every frame each step.
        self._pattern = [tuple(n for n in SCHEDULE if (k - offset[n]) % cycle[n] == 0)
                         for k in range(math.lcm(*cycle.values()))]
        period = len(self._pattern)
        self._steps_to_due = [next(j for j in range(period) if self._pattern[(k + j) % period])
                              for k in range(period)]
        self.record_every = max(1, int(round(record_dt_s / dt_s)))
        self.recorder = TruthRecorder(dt_s, self.record_every)
        # A target overlaps the ego car from its rear bumper at the ego's front to both lengths behind.
        self._behind_m = np.array([-(t.length_m + vehicle.length_m) for t in scenario.targets])
        self.n = 0
        self._sup_ref = (0.0, 0.0)  # (simulated, supervision) time at the end of the last advance
        self._driver_brake = False  # the taken-over driver's foot is on the brake (for DRIVER_INPUTS)
        self._grade_const = scenario.grade[0] if len(scenario.grade) == 1 else None

    @property
    def t_s(self) -> float:
        return self.n * self.dt_s

    @property
    def finished(self) -> bool:
        return self.n > self.n_steps

    def next_due_s(self) -> float:
        """Simulated time of the next step that sends frames (or the end of the scenario)."""
        n = self.n + self._steps_to_due[self.n % len(self._pattern)]
        return min(n, self.n_steps + 1) * self.dt_s

    def receive(self, msg: can.Message, now_s: float) -> None:
        """Take an ECU frame (at supervision time ``now_s``); anything else on the bus is ignored but counted
        if it claims one of our own ids."""
        name = self._ids.get(msg.arbitration_id)
        if name is None:
            if msg.arbitration_id in self._own_ids and not msg.is_extended_id:
                self.id_conflicts += 1
            return
        dec = self.network.decode(msg)
        if dec is None:
            return
        if name == "ACC_STATUS":
            self.hmi.receive(dec, now_s)
        else:
            self.actuators.receive(dec, now_s)

    def _scene(self, n: int):
        """Gaps, relative speeds and lateral offsets of every target at step n."""
        x_e, v_e = self.state.x_m, self.state.v_mps
        tr = self.traj
        gaps = [float(x) - x_e for x in tr.x_m[:, n]]
        rel = [float(v) - v_e for v in tr.v_mps[:, n]]
        ys = [float(y) for y in tr.y_m[:, n]]
        return gaps, rel, ys

    def _lead(self, n: int) -> tuple[float, float]:
        """(gap, closing speed) to the nearest vehicle in the ego car's path at step n; (inf, 0) if none."""
        if not len(self._behind_m):
            return math.inf, 0.0
        gaps = self.traj.x_m[:, n] - self.state.x_m
        ahead = (gaps > self._behind_m) & (np.abs(self.traj.y_m[:, n]) < CAR_WIDTH_M)
        if not ahead.any():
            return math.inf, 0.0
        k = int(np.argmin(np.where(ahead, gaps, np.inf)))
        return float(gaps[k]), self.state.v_mps - float(self.traj.v_mps[k, n])

    def _frames(self, due: tuple[str, ...], n: int, stamp: float) -> list[can.Message]:
        t = n * self.dt_s
        out = []
        radar = camera = None
        for name in due:
            if name == "VEHICLE_STATE":
                sig = self.sensors.vehicle(self.state.v_mps, self.state.a_mps2, self.state.brake_bar)
            elif name == "WHEEL_SPEEDS":
                sig = self.sensors.wheels(self.state.v_mps)
            elif name == "DRIVER_INPUTS":
                sig = self.driver.signals(t)
                if self._driver_brake:
                    sig["BrakePedalPressed"] = 1
            elif name in RADAR_FRAMES:
                if radar is None:
                    radar = self.sensors.radar(*self._scene(n))
                sig = radar[RADAR_FRAMES.index(name)]
            else:
                if camera is None:
                    camera = self.sensors.camera(*self._scene(n))
                sig = camera[CAMERA_FRAMES.index(name)]
            out.append(self.tx[self.sender[name]].encode(name, sig, stamp + t))
        return out

    def _command(self, t: float, n: int, takeover_from_s: float) -> Command:
        throttle, brake = self.actuators.command(t)
        if t >= takeover_from_s:
            gap, closing = self._lead(n)
            driver_bar = self.takeover.brake_bar(gap, closing, self.state.v_mps)
            self._driver_brake = driver_bar > 0.0
            return Command(self.vehicle.p.throttle_v_closed, max(brake, driver_bar))
        if not self._pedal_events:
            return Command(throttle, brake)
        pedals = self.driver.pedals(t)
        p = self.vehicle.p
        throttle = max(throttle, p.throttle_v_closed + pedals.accel_pct / 100.0 * (p.throttle_v_open - p.throttle_v_closed))
        brake = max(brake, p.driver_brake_bar if pedals.brake else 0.0)
        return Command(throttle, brake)

    def truth(self) -> tuple[dict[str, np.ndarray], dict]:
        """Ground-truth arrays (ego rows plus every target's trajectory) and meta, up to now."""
        tr = self.traj
        return self.recorder.finish(tr.x_m, tr.v_mps, tr.y_m, self._behind_m, CAR_WIDTH_M)

    def advance(self, t_end_s: float, sup_end_s: float | None = None, stamp: float = 0.0) -> list[can.Message]:
        """Emit the frames due and integrate, step by step, up to ``t_end_s``; frames stamped ``stamp + t``.

        ``sup_end_s`` is the supervision time at ``t_end_s`` (default: the same); the actuators judge the
        ECU's frames with it, and the HMI tells the driver when ACC became unavailable.
        """
        frames: list[can.Message] = []
        last = min(self.n_steps, int(math.floor(t_end_s / self.dt_s + 1e-9)))
        sup_end = t_end_s if sup_end_s is None else sup_end_s
        t_ref, sup_ref = self._sup_ref
        act = self.actuators
        act.plan(t_ref, sup_ref, sup_end)
        self.takeover.notice(t_ref, self.hmi.unavailable(sup_ref, act.fallback and act.ever_commanded))
        grade_const, pattern, takeover_from = self._grade_const, self._pattern, self.takeover.from_s
        while self.n <= last:
            n = self.n
            t = n * self.dt_s
            due = pattern[n % len(pattern)]
            if due:
                frames += self._frames(due, n, stamp)
            grade = grade_const if grade_const is not None else self.scenario.grade_at(t)
            cmd = self._command(t, n, takeover_from)
            s = self.state
            self.recorder.step(s.x_m, s.v_mps, s.a_mps2, cmd.throttle_v, cmd.brake_bar, s.brake_bar)
            self.state = self.vehicle.step(s, Command(self.powertrain_delay.push(cmd.throttle_v), cmd.brake_bar),
                                           grade)
            self.n += 1
        self._sup_ref = (t_end_s, sup_end)
        return frames

    def supervision_summary(self) -> dict:
        """The actuator interface's and the HMI's view of the ECU's frames, and the driver's take-over."""
        return {"actuators": self.actuators.summary(),
                "hmi_checks": self.hmi.monitor.checks_json(),
                "takeover": None if self.takeover.noticed_s is None else
                {"noticed_s": self.takeover.noticed_s, "reason": self.takeover.reason,
                 "braking_from_s": self.takeover.from_s},
                "id_conflicts": self.id_conflicts}
