"""``firmware-sim`` / ``python -m firmware_sim``: the emulated bench as a separate process."""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see idmbench/cli/main.py: tiny matrices, one thread


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="firmware-sim", description="Emulated IDM bench: DSP, DA, amplifier, piezo, stick-slip plant, laser.")
    link = p.add_mutually_exclusive_group()
    link.add_argument("--serial", default="pty", metavar="pty|tcp:PORT",
                      help="pty: a raw pty, prints READY <path>; tcp:PORT: listen on 127.0.0.1 (PORT 0 = any), prints READY socket://127.0.0.1:<port>")
    link.add_argument("--can", choices=["slcan-pty"], default=None,
                      help="slcan-pty: act as an SLCAN (CANable) adapter on a raw pty, prints READY <path> and TAP <monitor path>")
    p.add_argument("--device", metavar="FILE", default=None, help="device profile (TOML)")
    p.add_argument("--realtime", action="store_true", help="pace ticks to the wall clock and report overruns")
    p.add_argument("--substeps", type=int, default=8, help="plant sub-steps per tick (accuracy)")
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    from idmbench.model.profile import ProfileError, load_profile

    from firmware_sim.shell import ShellError, serve

    try:
        profile = load_profile(args.device)
        serve(args.serial, profile, realtime=args.realtime, substeps=args.substeps, can=args.can)
    except (ProfileError, ShellError) as exc:
        print(f"firmware-sim: error: {exc}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
