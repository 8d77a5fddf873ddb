"""The simulated plant behind a CAN node: decode commands, step the plant, encode sensors.

It speaks the same frames as the rig hardware, on its own python-can bus object and with
its own codec instance: plant and controller share no Python objects. Like real valve
amplifiers, it puts every valve to its safe position (assistance vented, load valve at null)
when command frames stop or fail their checks for longer than `command_timeout_s`.
"""
from rig.canio import FrameSender

import math

from plant_models.steering_rig import SENSOR_NAMES, TRUTH_NAMES, SteeringRigPlant
from rig.codec import RigCodec
from rig.safety import SAFE_COMMANDS, ReceiveChecker

VALVE_ORDER = ("right_meter_in_valve_frac", "right_meter_out_valve_frac",
               "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac")


class PlantDiverged(Exception):
    """The plant's state became non-finite: what it was given cannot be simulated."""


class PlantNode:
    def __init__(self, setup, bus, command_timeout_s=0.02, tamper=None, tamper_rx=None):
        self.bus = bus
        self.codec = RigCodec(setup.dbc_path)        # own instance, parsed from the file
        self.plant = SteeringRigPlant(setup.plant_parameters(), setup.period_s)
        self.substep_s = setup.plant.simulation.substep_s
        self.sensor_frames = self.codec.pickers("PLANT", SENSOR_NAMES)
        commands = [f for f in self.codec.sent_by("RIG") if f.every_cycle]
        self.checker = ReceiveChecker(self.codec.sent_by("RIG"), command_timeout_s)
        self.command_ids = {f.frame_id for f in commands}
        self.command_timeout_s = command_timeout_s
        self.valves = list(SAFE_COMMANDS)
        # fault injection: tamper(frame_id, data, now_s) -> data to send, or None to drop
        self.sender = FrameSender([f for f, _ in self.sensor_frames], tamper)
        self.sent = self.sender.sent
        self.dropped = self.sender.dropped
        self.commands_safe = True
        self.went_safe_at_s = None
        self._last_cmd_s = None
        self._valve_keys = {f.frame_id: tuple((k, VALVE_ORDER.index(k)) for k in f.keys
                                              if k in VALVE_ORDER) for f in commands}
        self.outputs = self.plant.outputs().tolist()
        # command loss: tamper_rx(frame_id, data, now_s) -> data, or None to lose the frame
        self.tamper_rx = tamper_rx

    def publish(self, now_s):
        """Send the sensor frames of the plant's present outputs, stamped now_s."""
        y = self.outputs
        for frame, pick in self.sensor_frames:
            self.sender.send(self.bus, frame, pick(y), now_s)

    def receive(self, now_s):
        """Take every pending command frame; go safe if commands are stale."""
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            data = bytes(msg.data)
            if self.tamper_rx is not None:
                data = self.tamper_rx(msg.arbitration_id, data, now_s)
                if data is None:
                    continue
            values, _ = self.checker.check(msg.arbitration_id, data, now_s)
            if values is None or msg.arbitration_id not in self.command_ids:
                continue
            for k, i in self._valve_keys[msg.arbitration_id]:
                self.valves[i] = values[k]
            self._last_cmd_s = now_s
            self.commands_safe = False
        if self._last_cmd_s is None or now_s - self._last_cmd_s > self.command_timeout_s:
            if not self.commands_safe:
                self.valves[:] = SAFE_COMMANDS
                self.commands_safe = True
                self.went_safe_at_s = now_s

    def advance(self, theta_ref_rad, omega_ref_rad_s):
        """Integrate one control period with the present valve commands; returns the plant's
        outputs (sensors and truth) at its end as a list."""
        y = self.plant.step(self.valves, theta_ref_rad, omega_ref_rad_s)
        if not math.isfinite(y.sum()):
            bad = [n for n, v in zip(TRUTH_NAMES, y.tolist()) if not math.isfinite(v)]
            raise PlantDiverged(f"the simulated plant diverged (non-finite {', '.join(bad)}): "
                                f"its parameters or overrides make it unstable at the "
                                f"substep {self.substep_s:g} s")
        self.outputs = y.tolist()
        return self.outputs
