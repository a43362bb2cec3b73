"""package.xml declares what the package imports (issue 10 item 5), by rosdep key.

Every module imported anywhere in terra_ros/ is either the standard library, part of the
package, a ROS package declared as exec_depend by its own name, or a Python distribution
declared by its rosdep key; keys that ros/rosdistro does not define are defined in
rosdep/terra_ros.yaml with a pip install rule.
"""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

#: Python module -> rosdep key (setup.py install_requires)
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "filterpy": "python3-filterpy-pip",
               "rosbags": "python3-rosbags-pip", "mcap": "python3-mcap-pip",
               "mcap_ros2": "python3-mcap-ros2-support-pip", "numba": "python3-numba-pip"}
#: modules that come with a declared dependency (the key that brings them)
PYTHON_KEYS.update({"PIL": "python3-matplotlib",          # Pillow: a matplotlib requirement
                    "backports": "python3-rosbags-pip",    # backports.zstd: rosbags' own
                    "lz4": "python3-mcap-pip",             # mcap's own requirement
                    "compression": "python3-rosbags-pip"})  # stdlib from 3.14; else backports
#: keys checked present in ros/rosdistro's rosdep/python.yaml (for Ubuntu noble)
ROSDISTRO_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
                  "python3-filterpy-pip", "python3-pytest"}
#: ROS packages: the module name is the package name
ROS_MODULES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "ament_index_python", "std_msgs",
               "std_srvs", "geometry_msgs", "sensor_msgs", "diagnostic_msgs", "rosgraph_msgs",
               "nav_msgs"}


def _imports() -> dict[str, str]:
    out = {}
    for path in (ROOT / "terra_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                out.setdefault(n.split(".")[0], str(path.relative_to(ROOT)))
    return out


def _exec_depends() -> set[str]:
    tree = ET.parse(ROOT / "package.xml")
    return {e.text.strip() for e in tree.getroot().iter("exec_depend")}


def test_every_import_is_declared():
    deps = _exec_depends()
    missing = []
    for mod, where in sorted(_imports().items()):
        if mod in sys.stdlib_module_names or mod == "terra_ros":
            continue
        key = mod if mod in ROS_MODULES else PYTHON_KEYS.get(mod)
        if key is None:
            missing.append(f"{mod} (imported in {where}): no rosdep key known to this test")
        elif key not in deps:
            missing.append(f"{mod} (imported in {where}): package.xml lacks <exec_depend>{key}")
    assert not missing, "\n".join(missing)


def test_pip_keys_not_in_rosdistro_are_defined_here():
    custom = yaml.safe_load((ROOT / "rosdep" / "terra_ros.yaml").read_text())
    for key in sorted(_exec_depends()):
        if key.startswith("python3-") and key not in ROSDISTRO_KEYS:
            assert key in custom, f"{key}: not a rosdistro key and not in rosdep/terra_ros.yaml"
            for platform in ("ubuntu", "debian"):
                assert custom[key][platform]["pip"]["packages"], (key, platform)
