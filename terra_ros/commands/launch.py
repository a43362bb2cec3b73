"""`terra-ros launch FILE [name:=value ...] [--print]`: start what a YAML launch file declares.

``ros2 launch`` is not on the package index here; this reads the same ROS 2 YAML launch
files (terra_ros.nodes.launch_yaml) and starts exactly their nodes, names, namespaces,
parameters and remappings with the installed executables, until Ctrl-C.
"""
from __future__ import annotations

import shlex
import signal
import sys
import time


def add_parser(sub):
    p = sub.add_parser("launch", help="start the nodes of a YAML launch file (launch/*.launch.yaml)",
                       description="Start exactly the nodes a ROS 2 YAML launch file declares "
                                   "(what `ros2 launch` does for this package's launch files).")
    p.add_argument("file", help="launch file: a path, or a name in share/terra_ros/launch "
                                "(rig, rover4)")
    p.add_argument("assignments", nargs="*", metavar="name:=value", help="launch arguments")
    p.add_argument("--print", action="store_true", dest="print_only",
                   help="print one command line per node and exit")
    p.add_argument("--log-dir", metavar="DIR", help="write each node's output to DIR/<node>.log")
    return p


def _interrupt(*_):
    raise KeyboardInterrupt


def run(args) -> int:
    from ..cli import CommandError
    from ..nodes import launch_yaml

    try:
        path = launch_yaml.resolve_launch_file(args.file)
        nodes = launch_yaml.load(path, launch_yaml.parse_assignments(args.assignments))
        commands = [n.command() for n in nodes]
    except launch_yaml.LaunchError as exc:
        raise CommandError(str(exc)) from None
    if args.print_only:
        for n, cmd in zip(nodes, commands):
            print(f"# {n.full_name}\n{shlex.join(cmd)}")
        return 0
    if args.log_dir:
        import os
        os.makedirs(args.log_dir, exist_ok=True)
    procs = launch_yaml.start(nodes, log_dir=args.log_dir)
    print(f"terra-ros launch {path}: {len(procs)} node(s): "
          + ", ".join(n.full_name for n in nodes) + " (Ctrl-C stops)", file=sys.stderr, flush=True)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)        # also when started with SIGINT ignored (&)
    try:
        while True:
            for n, p in zip(nodes, procs):
                if p.poll() is not None:
                    print(f"terra-ros launch: {n.full_name} exited with {p.returncode}; "
                          f"stopping the others", file=sys.stderr)
                    return p.returncode or 1
            time.sleep(0.2)
    except KeyboardInterrupt:
        return 0
    finally:
        launch_yaml.stop(procs)
