"""``bitshox stages``, ``bitshox cars`` (the bundled stages and car presets, with key figures) and
``bitshox view`` (a recording in the Rerun viewer)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from ..args import UsageError


def add_parser(sub) -> None:
    """The stages, cars and view subcommands."""
    sub.add_parser("stages", help="list the bundled stages")
    sub.add_parser("cars", help="list the car presets with key figures")
    v = sub.add_parser("view", help="open a recording in the Rerun viewer")
    v.add_argument("recording", help="a .rrd file")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead of a native window")


def cmd_stages(args) -> int:
    from ...world.stage import Stage, stages

    for name in stages():
        st = Stage.load(name)
        if st.is_network:
            net = st.network
            size = f"{net.lane_km:5.0f} lane-km, {len(net.roads)} roads, {len(net.junctions)} junctions"
            print(f"{name:16s} network {size}  {st.description}")
            continue
        kind = "closed" if st.route.closed else "open"
        print(f"{name:16s} {st.route.length / 1000:5.2f} km {kind:6s}  {st.description}")
    return 0


def cmd_cars(args) -> int:
    from ...model.spec import CarSpec, presets
    from ...physics.figures import car_figures

    print(f"{'preset':12s} {'model':7s} {'drive':5s} {'mass':>7s} {'wheelbase':>9s} {'0-100 km/h':>10s} {'brake':>6s} "
          f"{'ride Hz f/r':>11s} {'power':>7s} {'torque':>8s}  description")
    for name in presets():
        s = CarSpec.preset(name)
        f = car_figures(s)
        t100 = "-" if f["t100"] is None else f"{'~' if s.model == 'sim' else ''}{f['t100']:.1f} s"
        power = "-" if f["power_kw"] is None else f"{f['power_kw']:.0f} kW"
        torque = "-" if f["torque_nm"] is None else f"{f['torque_nm']:.0f} N·m"
        print(f"{name:12s} {s.model.value:7s} {s.drive.value:5s} {s.mass:5.0f} kg {s.wheelbase:7.2f} m {t100:>10s} "
              f"{f['brake_g']:4.2f} g {f['ride_hz'][0]:5.2f}/{f['ride_hz'][1]:4.2f} {power:>7s} {torque:>8s}  "
              f"{s.description}")
    return 0


def cmd_view(args) -> int:
    path = Path(args.recording)
    if not path.is_file():
        raise UsageError(f"{args.recording!r}: no such recording")
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).exists() and shutil.which(exe) is None:
        raise UsageError("the Rerun viewer ('rerun', installed with rerun-sdk) was not found on PATH")
    cmd = [exe, str(path)]
    if args.web:
        cmd = [exe, "--web-viewer", "--bind", "127.0.0.1", str(path)]
    return subprocess.call(cmd)
