"""Thin ROS 2 shell over the pure core (rclpy is imported only in this package).

* :mod:`terra_ros.nodes.wheel_sim` -- the virtual testbed as a node (CONTRACT.md topics).
* :mod:`terra_ros.nodes.estimator` -- the online estimator as a node.
* :mod:`terra_ros.nodes.msgs` -- message <-> core conversions (no DDS needed to test them).

The helpers here are shared by the nodes: locating a bundled YAML file both in a colcon
install (``share/terra_ros/config``) and in a source checkout / venv (``<repo>/config``),
and running a node until Ctrl-C / SIGTERM without a traceback.
"""
from __future__ import annotations

import functools
import sys
from pathlib import Path

REPO_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def config_dirs() -> list[Path]:
    """Directories searched for bundled YAML files, most specific first."""
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("terra_ros")) / "config")
    except Exception:  # not installed through colcon/ament: fall back to the checkout
        pass
    # a venv install of the package puts data_files under <prefix>/share/terra_ros/config
    dirs.append(Path(sys.prefix) / "share" / "terra_ros" / "config")
    dirs.append(REPO_CONFIG_DIR)
    return dirs


def resolve_config(name: str) -> Path:
    """An existing path as given, else ``name`` looked up in :func:`config_dirs`.

    Raises FileNotFoundError naming every place that was searched.
    """
    p = Path(name).expanduser()
    if p.is_file():
        return p
    if not p.is_absolute():
        for d in config_dirs():
            cand = d / p
            if cand.is_file():
                return cand
            if cand.suffix == "" and cand.with_suffix(".yaml").is_file():
                return cand.with_suffix(".yaml")
    searched = ", ".join(str(d) for d in config_dirs())
    raise FileNotFoundError(f"config file not found: {name} (searched the working directory, {searched})")


def wants_help(argv: list[str]) -> bool:
    """``-h/--help`` given outside the ``--ros-args`` section."""
    user = []
    in_ros = False
    for a in argv[1:]:
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif not in_ros:
            user.append(a)
    return "-h" in user or "--help" in user


def _range_text(rng) -> str:
    return "" if rng is None else f" (range {rng[0]:g} .. {rng[1]:g})"


def usage(prog: str, summary: str, params_file: str, params: dict) -> str:
    """``--help`` text of a node: how to pass parameters and what they are.

    ``params`` maps a name to (default, description) or (default, description, (lo, hi)).
    """
    rows = "\n".join(f"  {k:<20} {v[1]}" + _range_text(v[2] if len(v) > 2 else None)
                     + ("" if v[0] is None else f" [{v[0]}]")
                     for k, v in params.items())
    return (f"usage: {prog} [--ros-args -p NAME:=VALUE ... --params-file {params_file}]\n\n"
            f"{summary}\nParameters:\n{rows}")


def describe(description: str, value=None, value_range=None, read_only: bool = False):
    """A ParameterDescriptor with the description and, for numbers, the range.

    ``value_range`` (lo, hi) becomes a FloatingPointRange for a float value and an
    IntegerRange for an int value, so ``ros2 param describe`` shows the constraint and
    ``ros2 param set`` outside it is refused by rclpy before the node sees it.  Floats keep
    dynamic typing (``slip:=0`` in a params file is accepted and checked by the node).
    """
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    d = ParameterDescriptor(description=description, read_only=read_only,
                            dynamic_typing=isinstance(value, float))
    if value_range is not None and not isinstance(value, bool):
        lo, hi = value_range
        if isinstance(value, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
        elif isinstance(value, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
            d.type = ParameterType.PARAMETER_INTEGER       # set_descriptor checks the type
    return d


def declare_with_ranges(node, params: dict) -> None:
    """After the node checked its start values itself (with its own one-line reasons), put
    the ranges of ``params`` (name -> (default, description, (lo, hi))) on the descriptors.

    Declared first without a range so that an impossible start value gets the node's own
    message (``run.slip must be in [0, 1)``) instead of rclpy's exception.
    """
    for name, spec in params.items():
        if len(spec) < 3 or spec[2] is None or not node.has_parameter(name):
            continue
        value = node.get_parameter(name).value
        lo, hi = spec[2]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            continue          # an int given for a float (dynamic typing): the node checks it
        node.set_descriptor(name, describe(spec[1], value, spec[2]))


def node_main(make_node, prog: str, help_text: str, argv: list[str] | None = None) -> int:
    """Entry point of a node executable: ``--help`` or spin."""
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print(help_text)
        return 0
    return spin_node(make_node, prog, argv)


def spin_node(make_node, prog: str, argv: list[str] | None = None) -> int:
    """rclpy.init, build the node, spin until shutdown.

    Ctrl-C/SIGTERM exit cleanly (0); a configuration the node cannot start with is one
    line ``<prog>: error: ...`` and exit code 2, never a traceback.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from ..core.config import ConfigError
    from ..core.model import ModelError
    from ..core.testbed import SimulationError

    argv = list(sys.argv if argv is None else argv)
    rclpy.init(args=argv)
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ModelError, SimulationError, FileNotFoundError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError:
        if rclpy.ok():          # a take/wait interrupted by shutdown (SIGINT/SIGTERM) is fine
            raise
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


@functools.lru_cache(maxsize=None)
def _polled_group_class():
    from rclpy.callback_groups import CallbackGroup      # rclpy only where a node runs

    class PolledCallbackGroup(CallbackGroup):
        """Never executable: rclpy's executor leaves its entities out of the wait set."""

        def can_execute(self, entity) -> bool:
            return False

        def beginning_execution(self, entity) -> bool:
            return False

        def ending_execution(self, entity) -> None:
            pass
    return PolledCallbackGroup


def polled_group():
    """A callback group whose subscriptions the executor never waits on: the node takes
    their queued messages itself on a timer with :func:`drain_queued`, one executor wake-up
    per poll instead of one per message."""
    return _polled_group_class()()


def never_called(_msg) -> None:
    """The callback of a :func:`polled_group` subscription (the executor never calls it)."""


def drain_queued(inputs, budget: int) -> int:
    """Take what is queued on several subscriptions, one message per subscription in turn.

    ``inputs`` is a list of (subscription, handler).  The executor hands a subscription one
    message per wait; at hundreds of messages a second that wait costs more than the work.
    Taking the queued messages (as the executor does, ``Subscription.handle.take_message``)
    keeps the inputs interleaved; ``budget`` bounds one call so timers still run.  Returns the
    number of messages taken.
    """
    taken = 0
    while taken < budget:
        got = 0
        for sub, handler in inputs:
            try:
                with sub.handle:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception:           # destroyed / shutting down: the executor will see it
                return taken
            if info is not None:
                handler(info[0])
                got += 1
        if not got:
            break
        taken += got
    return taken
