"""``autopilot run``: fly the hardware, an MPU-6050 and a PCA9685 on the Pi's I2C bus.

    autopilot run --mavlink URL [--mavlink URL ...] | --no-mavlink
                  [--bus 1] [--mpu-address 0x68] [--pca-address 0x40] [--state-dir DIR] [--duration S]

The loop is the hardware backend, ``autopilot.runtime.hardware.HardwareRun``: one fixed-rate loop at LOOP_HZ
on the wall clock; its MAVLink links, flight log and console come from ``autopilot.runtime.assemble``.

There is no default MAVLink link: no address works on every Pi (``udpout:127.0.0.1`` reaches nothing
but the Pi itself, and a guessed serial port may be a console), and without a link the vehicle cannot
be armed at all, since a bare MPU-6050 vehicle flies on MANUAL_CONTROL sticks. So the command asks:
``--mavlink udpout:GCS_IP:14550`` for a ground station on the Wi-Fi, ``--mavlink /dev/serial0,57600``
for a telemetry radio on the UART (PX4's TELEM1 rate), or ``--no-mavlink`` for a bench run.

Errors (no /dev/i2c-N, no chip at an address, a wrong WHO_AM_I, bad parameters) end it with one line on
stderr and exit code 1; the motors are stopped on every way out (error, Ctrl-C, SIGTERM, the end of
``--duration``) and were stopped first thing, before the IMU was even looked at.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.cli.common import (
    add_plugin_options,
    default_state_dir,
    load_params,
    mavlink_url,
    plugin_selection,
    positive_seconds,
    sigterm_as_interrupt,
)
from autopilot.core.params import ParamError
from autopilot.core.slots import PluginError
from autopilot.drivers.mpu6050 import Mpu6050Error
from autopilot.drivers.pca9685 import Pca9685Error
from autopilot.runtime.assemble import assemble
from autopilot.runtime.hardware import STATUS_EVERY_S, HardwareError, HardwareRun

if TYPE_CHECKING:
    from autopilot.core.clock import Clock
    from autopilot.drivers.i2c import SMBusLike

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
# No GPS: the local frame has no place on the globe; MAVLink's global fields get this neutral point.
NO_ORIGIN = (0.0, 0.0, 0.0)


def _address(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        value = -1
    if not 0x03 <= value <= 0x77:
        raise argparse.ArgumentTypeError(f"expected a 7-bit I2C address such as 0x68, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    run = subparsers.add_parser("run", help="fly the hardware: MPU-6050 and PCA9685 on the Pi's I2C bus")
    run.add_argument("--bus", type=int, default=1, help="I2C bus number, /dev/i2c-N (default 1: Pi pins 3 and 5)")
    run.add_argument("--mpu-address", type=_address, default=0x68,
                     help="MPU-6050 address (default 0x68; AD0 high: 0x69)")
    run.add_argument("--pca-address", type=_address, default=0x40, help="PCA9685 address (default 0x40)")
    links = run.add_mutually_exclusive_group()
    links.add_argument("--mavlink", action="append", type=mavlink_url, metavar="URL",
                       help="a MAVLink link, repeatable: udpout:GCS_IP:14550 (Wi-Fi), /dev/serial0,57600 (radio), "
                            "udpin:0.0.0.0:14550, tcpin:0.0.0.0:5760; one is required unless --no-mavlink")
    links.add_argument("--no-mavlink", action="store_true", help="open no link (bench run: nothing can arm)")
    run.add_argument("--state-dir", type=Path, default=default_state_dir("hardware"),
                     help=f"parameters, mission, flight logs (default {default_state_dir('hardware')})")
    run.add_argument("--duration", type=positive_seconds, help="stop after this many seconds (default: until Ctrl-C)")
    run.add_argument("--quiet", action="store_true", help="print only errors")
    add_plugin_options(run)
    run.set_defaults(func=cmd_run)
    return run


def _open_smbus(bus: int) -> SMBusLike:
    try:
        from smbus2 import SMBus
    except ImportError:
        raise HardwareError("smbus2 is not installed: pip install -e '.[hw]'") from None
    return SMBus(bus)


def cmd_run(args: argparse.Namespace, open_bus: Callable[[int], SMBusLike] | None = None, clock: Clock | None = None,
            sleep: Callable[[float], None] = time.sleep) -> int:
    """``open_bus(n)`` gives the bus object (default ``smbus2.SMBus``; tests pass chip models)."""
    if not args.mavlink and not args.no_mavlink:
        print("autopilot run: say where the ground station is: --mavlink udpout:GCS_IP:14550 (Wi-Fi), "
              "--mavlink /dev/serial0,57600 (telemetry radio), or --no-mavlink", file=sys.stderr)
        return EXIT_USAGE
    say: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    try:
        plugins = plugin_selection(args)  # before the I2C bus is opened: a bad plug-in touches no chip
    except PluginError as e:
        print(f"autopilot run: {e}", file=sys.stderr)
        return EXIT_FAILED
    try:
        params = load_params(args.state_dir, stderr=args.quiet)
    except (ParamError, OSError) as e:
        print(f"autopilot run: {e}", file=sys.stderr)
        return EXIT_FAILED
    try:
        bus = (open_bus or _open_smbus)(args.bus)
    except OSError as e:
        print(f"autopilot run: cannot open I2C bus {args.bus} (/dev/i2c-{args.bus}): {e.strerror or e}; "
              f"enable I2C with raspi-config", file=sys.stderr)
        return EXIT_FAILED
    except HardwareError as e:
        print(f"autopilot run: {e}", file=sys.stderr)
        return EXIT_FAILED
    run = parts = None
    code = EXIT_OK
    urls = () if args.no_mavlink else tuple(args.mavlink)
    try:
        with sigterm_as_interrupt():
            run = HardwareRun(params, bus, args.mpu_address, args.pca_address, clock, sleep, plugins=plugins)
            parts = assemble(run, urls=urls, origin=NO_ORIGIN, state_dir=args.state_dir,
                             say=None if args.quiet else say, report_every_s=STATUS_EVERY_S)
            m = run.mpu
            say(f"MPU-6050 0x{args.mpu_address:02x}: {m.read_rate_hz:g} Hz (sampling at {m.sample_rate_hz:g} Hz), "
                f"DLPF_CFG {m.dlpf_cfg}, "
                f"+-{m.gyro_range_dps} deg/s, +-{m.accel_range_g} g; PCA9685 0x{args.pca_address:02x}: "
                f"{run.pca.frequency_hz:.1f} Hz, motors on channels {run.motors.channels} (PX4 quad-X order)")
            say(f"MAVLink (system 1, PX4 quadrotor): {', '.join(urls)}" if urls else "MAVLink: no links")
            say("IMU only: arm in STABILIZED or ACRO with MANUAL_CONTROL sticks; Ctrl-C stops")
            run.run(args.duration)
    except KeyboardInterrupt:
        pass
    except (HardwareError, Mpu6050Error, Pca9685Error, ParamError, ValueError, OSError) as e:
        print(f"autopilot run: {e}", file=sys.stderr)
        code = EXIT_FAILED
    finally:
        if parts is not None:
            parts.close()
        if run is not None:
            run.close()
            say(f"stopped: {run.summary()}")
        bus.close()
    return code
