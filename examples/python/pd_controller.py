#!/usr/bin/env python3
"""An external PD/PID controller for emslev, in Python, over iceoryx2 shared memory.

It takes the controller node's place in a run:

    emslev run scenarios/ch6-pd.toml --external controller --run-id demo
    python3 examples/python/pd_controller.py --run-id demo --scenario scenarios/ch6-pd.toml

Needs the PyPI package `iceoryx2` (0.10.x, the version emslev is built with). The message
structs below match the layout documented in the README ("Message layout"): repr(C), 8-byte
little-endian numbers, no padding, and the iceoryx2 type names EmsSensorV1 / EmsVoltageV1 /
EmsProgressV1. The law is the one of the controller node, in the same operation order:
u = u0 + Kp*e + Kd*de + Ki*I, I advanced by the rectangle rule after each tick.
Not supported here: injected latency and sensor noise (the Rust nodes apply them).
"""
import argparse
import ctypes
import math
import os
import sys
import time
import tomllib

import iceoryx2 as iox

QUEUE_DEPTH = 8192  # must equal emslev's transport::QUEUE_DEPTH (first creator decides)
FINAL = 1
RECORDER = 1 << 32  # progress `node` code of the recorder (nodes send their graph index)


class SensorMsg(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint64), ("time_ns", ctypes.c_uint64), ("flags", ctypes.c_uint64),
                ("gap_m", ctypes.c_double), ("gap_rate_m_s", ctypes.c_double), ("current_a", ctypes.c_double),
                ("position_m", ctypes.c_double), ("velocity_m_s", ctypes.c_double)]

    @staticmethod
    def type_name() -> str:
        return "EmsSensorV1"


class VoltageMsg(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint64), ("time_ns", ctypes.c_uint64), ("flags", ctypes.c_uint64),
                ("voltage_v", ctypes.c_double), ("error_m", ctypes.c_double), ("p_v", ctypes.c_double),
                ("d_v", ctypes.c_double), ("i_v", ctypes.c_double)]

    @staticmethod
    def type_name() -> str:
        return "EmsVoltageV1"


class ProgressMsg(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint64), ("time_ns", ctypes.c_uint64), ("flags", ctypes.c_uint64),
                ("node", ctypes.c_uint64), ("overruns", ctypes.c_uint64), ("written", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "EmsProgressV1"


assert ctypes.sizeof(SensorMsg) == 64 and ctypes.sizeof(VoltageMsg) == 64 and ctypes.sizeof(ProgressMsg) == 48


def scenario_value(sc, section, key, default):
    return sc.get(section, {}).get(key, default)


def pubsub(node, topic, payload, lossless=True):
    """Opens a topic's service with exactly emslev's settings (iox::pubsub_service)."""
    return (node.service_builder(iox.ServiceName.new("emslev" + topic))
            .publish_subscribe(payload)
            .enable_safe_overflow(not lossless)
            .subscriber_max_buffer_size(QUEUE_DEPTH if lossless else 16)
            .history_size(0)
            .max_publishers(8)
            .max_subscribers(8)
            .max_nodes(16)
            .open_or_create())


def event(node, topic):
    return (node.service_builder(iox.ServiceName.new("emslev" + topic))
            .event().max_notifiers(8).max_listeners(8).max_nodes(16).open_or_create())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--scenario", required=True, help="the run's scenario TOML (same as the other nodes)")
    ap.add_argument("--timeout-s", type=float, default=30.0)
    a = ap.parse_args()
    with open(a.scenario, "rb") as f:
        sc = tomllib.load(f)
    m = scenario_value(sc, "vehicle", "mass_kg", 15300.0)
    g = scenario_value(sc, "sim", "gravity_m_s2", 9.81)
    h = scenario_value(sc, "sim", "tick_s", 1e-5)
    n_turns = scenario_value(sc, "magnet", "turns", 800.0)
    area = scenario_value(sc, "magnet", "pole_area_m2", 0.25)
    r = scenario_value(sc, "magnet", "resistance_ohm", 9.71)
    d0 = scenario_value(sc, "magnet", "target_gap_m", 0.015)
    kp = float(scenario_value(sc, "controller", "kp", 20000.0))
    kd = float(scenario_value(sc, "controller", "kd", 28000.0))
    ki = float(scenario_value(sc, "controller", "ki", 0.0))
    limit = scenario_value(sc, "controller", "voltage_limit_v", None)
    if scenario_value(sc, "controller", "feedback", "gap") != "gap":
        sys.exit("this example implements gap feedback only")
    mu0 = 4.0e-7 * math.pi
    c = mu0 * n_turns * n_turns * area / 4.0
    u0 = r * (d0 * math.sqrt(m * g / c))

    iox.set_log_level_from_env_or(iox.LogLevel.Warn)
    config = iox.config.default()
    config.global_cfg.prefix = iox.FileName.new(f"emslev_{a.run_id}.")
    # emslev keeps iceoryx2's node and service files in the user's own directory (it makes it,
    # mode 0700, when its first node starts; the launcher starts before this process).
    config.global_cfg.root_path = iox.Path.new(f"/tmp/iceoryx2-emslev-{os.geteuid()}")
    node = iox.NodeBuilder.new().config(config).name(iox.NodeName.new("controller")).create(iox.ServiceType.Ipc)
    sensor = pubsub(node, "/plant/sensor", SensorMsg).subscriber_builder().buffer_size(QUEUE_DEPTH).create()
    progress = pubsub(node, "/progress", ProgressMsg, lossless=False).subscriber_builder().buffer_size(16).create()
    volt_service = pubsub(node, "/controller/voltage", VoltageMsg)
    volt = volt_service.publisher_builder().backpressure_strategy(iox.BackpressureStrategy.RetryUntilDelivered).max_loaned_samples(4).create()
    volt_wake = event(node, "/controller/voltage").notifier_builder().create()
    sensor_wake = event(node, "/plant/sensor").listener_builder().create()

    integral = 0.0
    k = 0
    start = time.monotonic()
    while True:
        s = sensor.receive()
        if s is None:
            if time.monotonic() - start > a.timeout_s:
                sys.exit(f"no /plant/sensor sample for tick {k} within {a.timeout_s} s")
            sensor_wake.timed_wait(iox.Duration.from_millis(5))
            continue
        y = s.payload().contents
        if y.tick != k:
            sys.exit(f"/plant/sensor: expected tick {k}, got {y.tick}")
        flags, tick, time_ns = y.flags, y.tick, y.time_ns
        e = y.gap_m - d0
        p_v = kp * e
        d_v = kd * y.gap_rate_m_s
        i_v = ki * integral
        unlimited = u0 + p_v + d_v + i_v
        u = unlimited if limit is None else max(-limit, min(limit, unlimited))
        saturated = u != unlimited
        if not (saturated and (unlimited - u) * ki * e > 0.0):
            integral += h * e
        del s
        out = volt.loan_uninit()
        out = out.write_payload(VoltageMsg(tick, time_ns, flags & FINAL, u, e, p_v, d_v, i_v))
        out.send()
        volt_wake.notify()
        start = time.monotonic()
        if flags & FINAL:
            break
        k += 1
    # Keep the publisher alive until the recorder reports it is done (iceoryx2 drops samples
    # of a publisher that goes away before they are taken).
    deadline = time.monotonic() + 20.0
    done = False
    while not done and time.monotonic() < deadline:
        p = progress.receive()
        if p is None:
            time.sleep(0.005)
            continue
        q = p.payload().contents
        done = q.node == RECORDER and (q.flags & FINAL) != 0
        del p
    print(f"external controller: {k + 1} ticks, last tick {k}", file=sys.stderr)


if __name__ == "__main__":
    main()
