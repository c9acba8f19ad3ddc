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
    p.add_argument("--stage", choices=["linear", "planar"], default=None,
                   help="without --device: the nominal linear bench (default) or the nominal planar stage")
    p.add_argument("--camera-dir", metavar="DIR", default=None,
                   help="planar stage: attach the emulated camera, its frames written into DIR (docs/camera.md)")
    p.add_argument("--realtime", action="store_true", help="pace ticks to the wall clock and report overruns")
    p.add_argument("--substeps", type=int, default=None,
                   help="plant sub-steps per tick (accuracy; default: 8 for the linear plant, the planar plant's own choice)")
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    from idmbench.model.profile import ProfileError, StageConfig, load_profile

    from firmware_sim.shell import ShellError, serve

    try:
        if args.device and args.stage:
            raise ProfileError("--stage is for the nominal benches; a --device profile says its own [stage]")
        profile = load_profile(args.device)
        if args.stage == "planar":
            import dataclasses

            profile = dataclasses.replace(profile, stage=StageConfig("planar"), source="<nominal planar>")
        if args.camera_dir and not profile.is_planar:
            raise ProfileError("--camera-dir: the camera looks at the planar stage; give a planar profile or --stage planar")
        serve(args.serial, profile, realtime=args.realtime, substeps=args.substeps, can=args.can, camera_dir=args.camera_dir)
    except (ProfileError, ShellError) as exc:
        print(f"firmware-sim: error: {exc}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
