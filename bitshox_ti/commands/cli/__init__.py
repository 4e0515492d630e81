"""The ``bitshox`` command.

    bitshox run STAGE [--cars N] [--car PRESET|FILE.toml ...] [--mix rally=0.5,family=0.5]
                      [--seconds T] [--hz PHYSICS_HZ] [--driver autopilot|traffic[:FILE]|constant|script:FILE|replay:FILE]
                      [--seed S] [--record out.rrd] [--record-hz 30] [--track 0,3,7] [--summary out.json]
                      [--threads K] [--quiet] [--checkpoint-every S [--checkpoint FILE.npz]]
    bitshox run --resume FILE.npz [--seconds T] [--record ...] [--summary ...]
    bitshox run STAGE ... --shard K/N [--recording-id ID]     (one shard of the field; see bitshox_ti/runs/shard.py)
    bitshox merge-summaries A.json B.json ... -o all.json     (the shards' summaries as one)
    bitshox stages
    bitshox cars
    bitshox view run.rrd [--web]
    bitshox drive STAGE [--car PRESET|FILE.toml] [--cars N] [--record out.rrd] [--no-viewer]
    bitshox traffic-report TRAJ.parquet [-o DIR] [--interval S] [--detector ROAD:S ...] [--quiet]
    bitshox sweep STAGE --car rally --vary FIELD=LOW:HIGH ... [--samples N | --grid 16x16]
                  [--method grid|random|sobol|cmaes] [--repeats 4] [--objective stage_time] [--out DIR]
                  [--ray [ADDRESS]]   (see bitshox_ti/commands/sweep and bitshox sweep --help)

Bad arguments or files give a one-line error naming what is wrong and exit code 2.

One module per command: ``run`` (run, merge-summaries), ``catalog`` (stages, cars, view), ``drive``,
``report`` (traffic-report); ``main`` builds the parser from them and dispatches. The sweep and the
benchmark bring their own parsers (``bitshox_ti.commands.sweep``, ``bitshox_ti.commands.bench``).
"""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
