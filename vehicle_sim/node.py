"""The simulator as a node on the bus, without a clock: integrate to a time, emit due frames.

:class:`SimNode` owns the vehicle, the scene, the sensors, the driver and the
truth recorder. It integrates at a fixed step (1 ms default); every frame it
sends is due on that grid at its DBC cycle time, with a small fixed offset per
frame so they do not all leave in the same millisecond. Actuator frames from the
ECU take effect from the next step; when they stop coming (ECU dead or hung) the
actuators fall back to closed throttle and no brake after three cycle times, as
a real actuator interface does.
"""

from __future__ import annotations

import math

import can
import numpy as np

from dbc import E2EStatus, Network
from vehicle_sim.driver import Driver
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
        self._pedal_events = any(e.action in ("brake_pedal", "accel_pedal") for e in scenario.driver_events)
        self.rx = network.receiver()
        self._actuator_ids = {network.frame_id("ACC_THROTTLE"), network.frame_id("ACC_BRAKE")}
        self.tx = {node: network.transmitter(node) for node in ("CHASSIS", "HMI", "RADAR", "CAMERA")}
        self.sender = {n: network.message(n).senders[0] for n in SCHEDULE}
        ms = dt_s * 1000.0
        cycle = {n: max(1, int(round(network.cycle_time_s(n) / dt_s))) for n in SCHEDULE}
        offset = {n: int(round(off / ms)) for n, off in SCHEDULE.items()}
        # The send pattern repeats every lcm of the cycles: look it up instead of testing every frame each step.
        self._pattern = [tuple(n for n in SCHEDULE if (k - offset[n]) % cycle[n] == 0)
                         for k in range(math.lcm(*cycle.values()))]
        self.ecu_throttle_v = vehicle.throttle_v_closed
        self.ecu_brake_bar = 0.0
        self._actuator_rx_n = {"ACC_THROTTLE": -1, "ACC_BRAKE": -1}
        self._actuator_timeout_n = {n: 3 * int(round(network.cycle_time_s(n) / dt_s)) for n in self._actuator_rx_n}
        self.record_every = max(1, int(round(record_dt_s / dt_s)))
        self.recorder = TruthRecorder(dt_s, self.record_every)
        # A target overlaps the ego car from its rear bumper at the ego's front to both lengths behind.
        self._behind_m = np.array([-(t.length_m + vehicle.length_m) for t in scenario.targets])
        self.n = 0
        self._grade_const = scenario.grade[0] if len(scenario.grade) == 1 else None

    @property
    def t_s(self) -> float:
        return self.n * self.dt_s

    @property
    def finished(self) -> bool:
        return self.n > self.n_steps

    def receive(self, msg: can.Message) -> None:
        """Take an actuator frame from the ECU (anything else on the bus is ignored).

        As at the ECU, a frame failing its CRC or repeating its counter (a frozen
        sender) is not taken, so a broken ECU ends in the actuators' safe fallback.
        """
        if msg.arbitration_id not in self._actuator_ids:
            return
        dec = self.rx.decode(msg)
        if dec is None or dec.status not in (E2EStatus.OK, E2EStatus.COUNTER_SKIPPED):
            return
        s = dec.signals
        self._actuator_rx_n[dec.name] = self.n
        if dec.name == "ACC_THROTTLE":
            self.ecu_throttle_v = s["ThrottleVoltage"] if s["ThrottleActive"] else self.vehicle.p.throttle_v_closed
        else:
            self.ecu_brake_bar = s["BrakePressure"] if s["BrakeActive"] else 0.0

    def _scene(self, n: int):
        """Gaps, relative speeds and lateral offsets of every target at step n."""
        x_e, v_e = self.state.x_m, self.state.v_mps
        tr = self.traj
        gaps = [float(x) - x_e for x in tr.x_m[:, n]]
        rel = [float(v) - v_e for v in tr.v_mps[:, n]]
        ys = [float(y) for y in tr.y_m[:, n]]
        return gaps, rel, ys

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

    def _command(self, t: float) -> Command:
        rx, timeout = self._actuator_rx_n, self._actuator_timeout_n
        if self.n - rx["ACC_THROTTLE"] > timeout["ACC_THROTTLE"]:
            self.ecu_throttle_v = self.vehicle.p.throttle_v_closed
        if self.n - rx["ACC_BRAKE"] > timeout["ACC_BRAKE"]:
            self.ecu_brake_bar = 0.0
        if not self._pedal_events:
            return Command(self.ecu_throttle_v, self.ecu_brake_bar)
        pedals = self.driver.pedals(t)
        p = self.vehicle.p
        throttle = max(self.ecu_throttle_v, p.throttle_v_closed + pedals.accel_pct / 100.0 * (p.throttle_v_open - p.throttle_v_closed))
        brake = max(self.ecu_brake_bar, p.driver_brake_bar if pedals.brake else 0.0)
        return Command(throttle, brake)

    def truth(self) -> tuple[dict[str, np.ndarray], dict]:
        """Ground-truth arrays (ego rows plus every target's trajectory) and meta, up to now."""
        tr = self.traj
        return self.recorder.finish(tr.x_m, tr.v_mps, tr.y_m, self._behind_m, CAR_WIDTH_M)

    def advance(self, t_end_s: float, stamp: float = 0.0) -> list[can.Message]:
        """Emit the frames due and integrate, step by step, up to ``t_end_s``; frames stamped ``stamp + t``."""
        frames: list[can.Message] = []
        last = min(self.n_steps, int(math.floor(t_end_s / self.dt_s + 1e-9)))
        grade_const, pattern = self._grade_const, self._pattern
        while self.n <= last:
            n = self.n
            t = n * self.dt_s
            due = pattern[n % len(pattern)]
            if due:
                frames += self._frames(due, n, stamp)
            grade = grade_const if grade_const is not None else self.scenario.grade_at(t)
            cmd = self._command(t)
            s = self.state
            self.recorder.step(s.x_m, s.v_mps, s.a_mps2, cmd.throttle_v, cmd.brake_bar, s.brake_bar)
            self.state = self.vehicle.step(s, Command(self.powertrain_delay.push(cmd.throttle_v), cmd.brake_bar),
                                           grade)
            self.n += 1
        return frames
