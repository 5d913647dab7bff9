"""The sidecar's main loop: a pseudo-terminal serial bus in front of the MuJoCo robot.

The controller opens the pty's slave end (published as a symlink) as if it were the USB serial
adapter; the sidecar reads the master end, answers as the servos, and steps physics either in
lock-step (a fixed number of steps per sync write of goal positions: deterministic, as fast as
the controller talks) or in real time (physics follows the wall clock). Bus_Watchdog runs on
the wall clock in both modes, like the servo's own timer. On SIGTERM / SIGINT or at the end of
`--duration-s`, the JSON report is written atomically and the link removed.
With `--zenoh` the bus is zenoh JointState instead of a pty (see zenoh_bridge.py).
With `--slcan-pty` (one bus) or `--slcan BUS=LINK` (repeatable: several buses, one pty each,
one physics) the ptys are SLCAN adapters with the MIT motors of those CAN buses behind them.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import select
import signal
import sys
import time
import tomllib
import tty
from pathlib import Path

from . import can_mit
from . import partner as partner_mod
from . import protocol as p
from .robot import DynamixelRobot, MitRobot, repo_root
from .servo import DynamixelBusEmulator

DEFAULT_STEPS_PER_SYNC = 5
# How often the loop wakes without traffic (watchdog checks, stop flag), s.
IDLE_POLL_S = 0.002
# Lock-step: with no goal sync write for this long (s, wall clock), each sync read advances one
# round instead, so time goes on for a controller that only reads (damped or holding servos).
IDLE_ROUND_S = 0.05
# Real-time mode never runs more than this many steps to catch up after a stall.
MAX_CATCH_UP_STEPS = 50


class PtyLink:
    """A raw, echo-free pseudo-terminal whose slave path is published as a symlink."""

    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        # Raw mode also clears ECHO; the slave fd stays open here so the master never sees EIO
        # while the controller reopens the port.
        tty.setraw(self.slave)
        tty.setraw(self.master)
        self.slave_path = os.ttyname(self.slave)
        self.link = link
        tmp = link.with_name(link.name + f".tmp{os.getpid()}")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(self.slave_path, tmp)
        os.replace(tmp, link)

    def close(self) -> None:
        try:
            if self.link.is_symlink() and os.readlink(self.link) == self.slave_path:
                self.link.unlink()
        except OSError:
            pass
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class CanChannel:
    """One emulated SLCAN adapter: its pty, line protocol and counters, the motors of one bus."""

    def __init__(self, bus: str, link: Path) -> None:
        self.bus = bus
        self.adapter = can_mit.SlcanAdapter()
        self.unknown_motor = 0
        self.register_writes = 0
        self.link = PtyLink(link)

    def slcan_report(self) -> dict:
        return {**self.adapter.counters.__dict__, "bitrate": self.adapter.bitrate,
                "open": self.adapter.open, "unknown_motor": self.unknown_motor,
                "register_writes": self.register_writes}


def can_links(args: argparse.Namespace) -> list[tuple[str, Path]]:
    """(bus, link) of every emulated SLCAN adapter: `--slcan BUS=LINK`s or `--slcan-pty`."""
    if getattr(args, "slcan", None):
        return [parse_slcan_spec(v) for v in args.slcan]
    if args.slcan_pty is not None:
        return [(args.can_bus, Path(args.slcan_pty))]
    return []


def parse_slcan_spec(value: str) -> tuple[str, Path]:
    bus, sep, link = value.partition("=")
    if not sep or not bus or not link:
        raise ValueError(f"--slcan {value!r}: expected BUS=LINK")
    return bus, Path(link)


class Sidecar:
    """Bus emulator + robot + link(s), and the counters of the run."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        links = can_links(args)
        self.can = bool(links)
        self.robot: DynamixelRobot | MitRobot
        self.partner = partner_mod.PartnerScene(args) if args.partner_file else None
        edit = self.partner.edit_spec if self.partner else None
        self.channels: list[CanChannel] = []
        if self.can:
            self.robot = MitRobot(args.robot, args.scene, [b for b, _ in links], edit)
            # (bus, motor id) of the motors commanded since the last lock-step round.
            self.commanded: set[tuple[str, int]] = set()
        else:
            self.robot = DynamixelRobot(args.robot, args.scene, edit)
            self.bus = DynamixelBusEmulator(self.robot.servos)
            for spec in args.hardware_error:
                sid, bits = (int(x, 0) for x in spec.split(":"))
                self.bus.servos[sid].set_hardware_error(bits)
            self.robot.publish_present()
        if self.partner:
            self.partner.bind(self.robot.model, self.robot.data)
            self.partner.goal_source = lambda: self.robot.goal_rad
            self.robot.stats.observers.append(self.partner.after_step)
            self.partner.open_publisher()
        self.decoder = p.Decoder()
        # Lock-step: wall time of the last physics round.
        self.last_round_s = time.monotonic()
        self.latencies_s: list[float] = []
        self.stop = False
        self.started_s = time.monotonic()
        if self.can:
            try:
                for bus, link in links:
                    self.channels.append(CanChannel(bus, link))
            except OSError:
                for ch in self.channels:
                    ch.link.close()
                raise
            self.by_fd = {ch.link.master: ch for ch in self.channels}
            self.link = self.channels[0].link
            self.adapter = self.channels[0].adapter  # the one-bus case's
        else:
            self.link = PtyLink(Path(args.dynamixel_pty))
        # Line-buffered: a killed sidecar still leaves its trace up to the last packet.
        self.trace = open(args.trace, "w", buffering=1) if args.trace else None  # noqa: SIM115

    def request_stop(self, *_: object) -> None:
        self.stop = True

    def run(self) -> None:
        a = self.args
        dt = float(self.robot.model.opt.timestep)
        t0 = time.monotonic()
        steps_done = 0
        fds = list(self.by_fd) if self.can else [self.link.master]
        while not self.stop:
            now = time.monotonic()
            if a.duration_s is not None and now - t0 >= a.duration_s:
                break
            timeout = IDLE_POLL_S
            if not a.lock_step:
                timeout = max(0.0, min(timeout, t0 + (steps_done + 1) * dt - now))
            ready, _, _ = select.select(fds, [], [], timeout)
            for fd in ready:
                self._serve(time.monotonic(), fd)
            now = time.monotonic()
            servos = [] if self.can else self.robot.servos
            for s in servos:
                s.tick_watchdog(now)
            for m in self.robot.motors if self.can else []:
                m.tick_timeout(now)
            if not a.lock_step:
                due = int((now - t0) / dt) - steps_done
                if due > 0:
                    n = min(due, MAX_CATCH_UP_STEPS)
                    self.robot.step(n)
                    # A stall is dropped, not replayed: real time means now, not catch-up.
                    steps_done += due
            elif any(s.watchdog_tripped for s in servos):
                # The frozen goal must reach the actuators even if no sync write comes again.
                self.robot.apply_goals()

    def _serve(self, t_read: float, fd: int | None = None) -> None:
        fd = self.link.master if fd is None else fd
        try:
            data = os.read(fd, 4096)
        except OSError as e:
            if e.errno in (errno.EIO, errno.EAGAIN):
                return
            raise
        ch = self.by_fd[fd] if self.can else None
        if self.trace:
            tag = f"[{ch.bus}]" if ch is not None and len(self.channels) > 1 else ""
            self.trace.write(f"{t_read:.6f} rx{tag} {data.hex(' ')}\n")
        if ch is not None:
            self._serve_slcan(ch, data, t_read)
            return
        replies: list[bytes] = []
        for ins in self.decoder.feed(data):
            if (self.args.lock_step and ins.instruction == p.SYNC_READ
                    and t_read - self.last_round_s >= IDLE_ROUND_S):
                # No goal write for a while (a controller that damped its servos, or lets
                # them hold, and only reads): time goes on all the same, one round per read.
                self.robot.step(self.args.steps_per_sync)
                self.last_round_s = t_read
            out, goal_sync = self.bus.handle(ins, t_read)
            # Reads see the servos as they are now (the physics of the last step).
            if goal_sync and self.args.lock_step:
                self.robot.step(self.args.steps_per_sync)
                self.last_round_s = t_read
            replies.extend(out)
        if replies:
            os.write(self.link.master, b"".join(replies))
            if self.trace:
                self.trace.write(f"{t_read:.6f} tx {b''.join(replies).hex(' ')}\n")
            self.latencies_s.append(time.monotonic() - t_read)

    def _serve_slcan(self, ch: CanChannel, data: bytes, t_read: float) -> None:
        """Frames from one adapter; the replies go back on that adapter's pty."""
        r = self.robot
        frames, out = ch.adapter.feed(data)
        replies = bytearray(out)
        for can_id, extended, payload in frames:
            write = None
            if not extended and can_id == can_mit.REGISTER_ID:
                write = can_mit.parse_register_write(payload)
            if write is not None:
                mid, rid, value = write
                km = r.motor_index(mid, ch.bus)
                if km is None or not r.motors[km].write_register(rid, value):
                    ch.unknown_motor += 1
                else:
                    ch.register_writes += 1
                continue
            k = None if extended else r.motor_index(can_id, ch.bus)
            if k is None or len(payload) != 8:
                ch.unknown_motor += 1
                continue
            motor = r.motors[k]
            q, dq = r.motor_angle(k)
            motor.receive(payload, q, t_read)
            is_command = payload not in (can_mit.ENABLE, can_mit.DISABLE, can_mit.SET_ZERO,
                                         can_mit.CLEAR_FAULT)
            fb = can_mit.encode_feedback(
                motor.id, 1 if motor.enabled else 0, q - motor.zero_rad, dq,
                motor.torque_nm(q, dq), motor.limits,
            )
            replies += can_mit.encode_frame(self.args.can_feedback_id, fb)
            ch.adapter.counters.replies += 1
            if is_command and motor.enabled:
                self.commanded.add((ch.bus, motor.id))
                # Lock-step: one round = a command to every motor of every emulated bus.
                if self.args.lock_step and len(self.commanded) == len(r.motors):
                    r.step(self.args.steps_per_sync)
                    self.commanded.clear()
        if replies:
            os.write(ch.link.master, bytes(replies))
            self.latencies_s.append(time.monotonic() - t_read)
            if self.trace:
                tag = f"[{ch.bus}]" if len(self.channels) > 1 else ""
                self.trace.write(f"{t_read:.6f} tx{tag} {bytes(replies)!r}\n")

    def report(self) -> dict:
        out = self._report_can() if self.can else self._report_dynamixel()
        out["wall_time_s"] = time.monotonic() - self.started_s
        out["real_time_factor"] = self.robot.stats.real_time_factor()
        if self.partner:
            out["partner"] = self.partner.report()
        return out

    def _latency(self) -> dict:
        lat = sorted(self.latencies_s)

        def pct(q: float) -> float | None:
            return lat[min(len(lat) - 1, int(q * len(lat)))] * 1e6 if lat else None

        return {
            "count": len(lat),
            "mean": sum(lat) / len(lat) * 1e6 if lat else None,
            "p50": pct(0.5),
            "p99": pct(0.99),
            "max": lat[-1] * 1e6 if lat else None,
        }

    def _report_can(self) -> dict:
        r = self.robot
        joints = r.stats.joints()
        per_bus = {ch.bus: ch.slcan_report() for ch in self.channels}
        if len(self.channels) == 1:
            slcan = per_bus[self.channels[0].bus]
            can_bus, pty = self.channels[0].bus, self.link.slave_path
        else:
            # Several buses: the counters summed, bitrate where all agree, open where all are.
            slcan = {k: sum(v[k] for v in per_bus.values())
                     for k in next(iter(per_bus.values())) if k not in ("bitrate", "open")}
            rates = {v["bitrate"] for v in per_bus.values()}
            slcan["bitrate"] = rates.pop() if len(rates) == 1 else None
            slcan["open"] = all(v["open"] for v in per_bus.values())
            can_bus = [ch.bus for ch in self.channels]
            pty = {ch.bus: ch.link.slave_path for ch in self.channels}
        return {
            "robot": r.robot,
            "scene": r.scene,
            "can_bus": can_bus,
            "mode": "lock_step" if self.args.lock_step else "real_time",
            "steps_per_sync": self.args.steps_per_sync,
            "timestep_s": float(r.model.opt.timestep),
            "sim_time_s": float(r.data.time),
            "physics_steps": r.stats.steps,
            "pty": pty,
            "slcan": slcan,
            "can_buses": {
                ch.bus: {
                    "pty": ch.link.slave_path,
                    "link": str(ch.link.link),
                    "slcan": per_bus[ch.bus],
                    "unknown_motor": ch.unknown_motor,
                    "register_writes": ch.register_writes,
                    "motors": {str(r.map[k].motor_id): r.map[k].joint
                               for k in r.bus_motors[ch.bus]},
                }
                for ch in self.channels
            },
            "motor_timeouts": {f"{mm.bus}/{m.id}": {"timeout_s": m.timeout_s,
                                                    "tripped": m.timeouts}
                               for mm, m in zip(r.map, r.motors)},
            "reply_latency_us": self._latency(),
            **r.stats.summary(joints),
            "joints": joints,
        }

    def _report_dynamixel(self) -> dict:
        r, c = self.robot, self.bus.counters
        joints = r.stats.joints()
        return {
            "robot": r.robot,
            "scene": r.scene,
            "mode": "lock_step" if self.args.lock_step else "real_time",
            "steps_per_sync": self.args.steps_per_sync,
            "timestep_s": float(r.model.opt.timestep),
            "sim_time_s": float(r.data.time),
            "physics_steps": r.stats.steps,
            "pty": self.link.slave_path,
            "packets": {
                "received": c.packets,
                "replies": c.replies,
                "by_instruction": c.by_instruction,
                "crc_errors": self.decoder.crc_errors,
                "discarded_bytes": self.decoder.discarded_bytes,
                "bad_length": self.decoder.oversized,
                "unknown_id": c.unknown_id,
                "unsupported": c.unsupported,
                "write_errors": c.write_errors,
                "sync_goal_writes": c.sync_goal_writes,
            },
            "reply_latency_us": self._latency(),
            **r.stats.summary(joints),
            "joints": joints,
        }

    def close(self) -> None:
        if self.partner:
            self.partner.close()
        for ch in self.channels:
            if ch.link is not self.link:
                ch.link.close()
        self.link.close()
        if self.trace:
            self.trace.close()


def write_json_atomic(path: Path, value: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=2, sort_keys=True))
    os.replace(tmp, path)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m symoflow_sim", description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="op3", help="robot folder under robots/ (default op3)")
    ap.add_argument("--scene", choices=["fixed", "free"], default="fixed")
    bus = ap.add_mutually_exclusive_group(required=True)
    bus.add_argument("--dynamixel-pty", metavar="LINK_PATH",
                     help="symlink to create, pointing at the emulated Dynamixel bus's pty")
    bus.add_argument("--slcan-pty", metavar="LINK_PATH",
                     help="symlink to create, pointing at an emulated SLCAN adapter with the "
                          "MIT motors of --can-bus behind it")
    bus.add_argument("--slcan", action="append", default=None, metavar="BUS=LINK_PATH",
                     help="emulate the SLCAN adapter of CAN bus BUS of driver.toml on a pty "
                          "published as LINK_PATH (repeatable: several buses, one physics)")
    bus.add_argument("--zenoh", action="store_true",
                     help="serve JointState commands and feedback over zenoh (see zenoh_bridge.py) "
                          "instead of a pty bus")
    ap.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                    help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                    help="zenoh endpoint to connect to (repeatable)")
    ap.add_argument("--zenoh-namespace", default="/",
                    help="ROS namespace of the keys, as zenoh-bridge-ros2dds's (default /)")
    ap.add_argument("--zenoh-command-topic", default="/joint_command")
    ap.add_argument("--zenoh-feedback-topic", default="/joint_states")
    ap.add_argument("--zenoh-feedback-encoding", choices=["cdr", "compact", "both"],
                    default="both", help="encoding(s) of the published feedback (default both)")
    ap.add_argument("--zenoh-rate-hz", type=float, default=100.0,
                    help="feedback rate in real-time mode (default 100)")
    ap.add_argument("--ready-file", type=Path, default=None, metavar="PATH",
                    help="create PATH once the bus is serving (for scripts and tests)")
    ap.add_argument("--can-bus", default="can3",
                    help="which bus of driver.toml the --slcan-pty adapter carries (default can3)")
    ap.add_argument("--can-feedback-id", type=lambda v: int(v, 0), default=0,
                    help="CAN id of the motors' replies (Damiao MST_ID, default 0)")
    ap.add_argument("--lock-step", action="store_true",
                    help="advance physics only on sync writes of goal positions (Dynamixel) "
                         "or once every motor of every emulated CAN bus got a MIT command "
                         "(SLCAN)")
    ap.add_argument("--steps-per-sync", type=int, default=DEFAULT_STEPS_PER_SYNC,
                    help="physics steps per sync write in lock-step mode (default 5 = 10 ms)")
    ap.add_argument("--duration-s", type=float, default=None, help="stop after this many seconds")
    ap.add_argument("--report", type=Path, default=None, metavar="FILE.json")
    ap.add_argument("--trace", type=Path, default=None, metavar="FILE",
                    help="log every received and sent byte chunk in hex (debugging)")
    ap.add_argument("--hardware-error", action="append", default=[], metavar="ID:BITS",
                    help="start servo ID with Hardware_Error_Status BITS (fault injection)")
    partner_mod.add_arguments(ap)
    args = ap.parse_args(argv)
    partner_mod.check_arguments(ap, args)
    if args.steps_per_sync < 1:
        ap.error("--steps-per-sync must be >= 1")
    if args.zenoh and not (args.zenoh_listen or args.zenoh_connect):
        ap.error("--zenoh needs --zenoh-listen or --zenoh-connect (scouting is off)")
    if not 0.0 < args.zenoh_rate_hz <= 10_000.0:
        ap.error("--zenoh-rate-hz must be in (0, 10000]")
    if args.slcan:
        check_slcan(ap, args)
    return args


def check_slcan(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """`--slcan BUS=LINK`s: each BUS of driver.toml's [buses] once, each LINK once."""
    toml = repo_root() / "robots" / args.robot / "driver.toml"
    try:
        cfg = tomllib.loads(toml.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        ap.error(f"--slcan: robot {args.robot!r}: {e}")
    known = set(cfg.get("buses", {})) | {m.get("bus") for m in cfg.get("motor", [])}
    if cfg.get("bus") != "can":
        ap.error(f"--slcan: robots/{args.robot}/driver.toml is not a CAN robot")
    buses: set[str] = set()
    links: dict[str, str] = {}
    for value in args.slcan:
        try:
            bus, link = parse_slcan_spec(value)
        except ValueError as e:
            ap.error(str(e))
        if bus not in known:
            ap.error(f"--slcan {value}: bus {bus!r} is not in robots/{args.robot}/driver.toml "
                     f"(buses: {', '.join(sorted(b for b in known if b))})")
        if bus in buses:
            ap.error(f"--slcan {value}: bus {bus!r} given twice")
        buses.add(bus)
        key = os.path.abspath(link)
        if key in links:
            ap.error(f"--slcan {value}: link {str(link)!r} already carries bus {links[key]!r}")
        links[key] = bus


def write_trajectory(args: argparse.Namespace, partner) -> None:
    if partner is not None and args.record_trajectory is not None:
        partner.write_trajectory(args.record_trajectory, args.robot, args.scene)
        print(f"symoflow_sim: trajectory {args.record_trajectory} "
              f"({len(partner.traj_t)} samples)", flush=True)


def touch_ready(path: Path | None) -> None:
    if path is not None:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(f"{os.getpid()}\n")
        os.replace(tmp, path)


def main_zenoh(args: argparse.Namespace) -> int:
    from .zenoh_bridge import ZenohBridge

    try:
        bridge = ZenohBridge(args)
    except Exception as e:  # noqa: BLE001 - zenoh raises its own ZError; report and exit 2
        print(f"symoflow_sim: {e}", file=sys.stderr)
        return 2
    stop = False

    def request_stop(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    print(f"symoflow_sim: zenoh commands {bridge.command_keys}, feedback "
          f"{[k for _, k in bridge.feedback_keys]}", flush=True)
    touch_ready(args.ready_file)
    try:
        bridge.run(lambda: stop, args.duration_s)
    finally:
        if args.report is not None:
            write_json_atomic(args.report, bridge.report())
        write_trajectory(args, bridge.partner)
        bridge.close()
        if args.ready_file is not None and args.ready_file.exists():
            args.ready_file.unlink()
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.zenoh:
        return main_zenoh(args)
    try:
        sidecar = Sidecar(args)
    except (OSError, ValueError, KeyError, partner_mod.PartnerFileError) as e:
        print(f"symoflow_sim: {e}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, sidecar.request_stop)
    signal.signal(signal.SIGINT, sidecar.request_stop)
    for link in [ch.link for ch in sidecar.channels] or [sidecar.link]:
        print(f"symoflow_sim: {link.link} -> {link.slave_path}", flush=True)
    touch_ready(args.ready_file)
    try:
        sidecar.run()
    finally:
        if args.report is not None:
            write_json_atomic(args.report, sidecar.report())
        write_trajectory(args, sidecar.partner)
        sidecar.close()
    return 0
