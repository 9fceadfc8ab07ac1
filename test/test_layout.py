"""The layout: only the ROS layer imports rclpy, the docs' module map matches the code, and the
project stands alone (no comment or doc points at a file outside the repository)."""

import ast
import re
import subprocess
from pathlib import Path

import tomllib

import vidpred_ros

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vidpred_ros"
ROS_MODULES = {"rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "std_srvs", "builtin_interfaces",
               "rcl_interfaces", "tf2_msgs", "ament_index_python", "diagnostic_msgs", "launch", "launch_ros"}


def imported(path: Path) -> set[str]:
    """The top-level modules a file imports."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def tracked_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split()
    return [ROOT / name for name in listed if (ROOT / name).is_file()]


#: Rooms of the package and the rooms each must not import: data flows one way (docs/architecture.md).
FORBIDDEN = {
    "robot": {"data", "model", "serve", "plan", "train", "sim", "ros", "apps", "bench", "pictures"},
    "model": {"robot", "data", "serve", "plan", "train", "sim", "ros", "apps", "bench", "pictures"},
    "data": {"serve", "plan", "train", "ros", "apps", "bench", "pictures"},
    "serve": {"data", "train", "sim", "ros", "apps", "bench", "pictures"},
    "collect": {"data", "model", "serve", "plan", "train", "sim", "ros", "apps", "bench", "pictures"},
    "plan": {"robot", "data", "model", "serve", "train", "sim", "ros", "apps", "bench", "pictures"},
    "ros": {"data", "train", "apps"},
}


def package_imports(path: Path) -> set[str]:
    """The rooms of vidpred_ros a file imports (``vidpred_ros.X...`` -> X)."""
    rooms = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "vidpred_ros":
            rooms |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("vidpred_ros."):
            rooms.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            rooms |= {a.name.split(".")[1] for a in node.names if a.name.startswith("vidpred_ros.")}
    return rooms


def test_each_room_imports_only_upstream_of_it() -> None:
    """The robot interface and the model stand alone; the converters (data/) and the serving core are apart:
    the node and serve/ use the robot interface, never a converter."""
    offenders = [f"{path.relative_to(PACKAGE)} imports {sorted(package_imports(path) & forbidden)}"
                 for room, forbidden in FORBIDDEN.items() for path in (PACKAGE / room).rglob("*.py")
                 if package_imports(path) & forbidden]
    assert offenders == []


def test_no_ros_imports_outside_the_ros_layer() -> None:
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if "ros" in path.relative_to(PACKAGE).parts[:1]:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ROS_MODULES or n.startswith("vidpred_ros.srv") or
                   n.startswith("vidpred_ros.msg") for n in names):
                offenders.append(f"{path.relative_to(PACKAGE)}: {names}")
    assert not offenders


def test_package_xml_declares_every_ros_package_the_nodes_and_launch_files_import() -> None:
    """rosdep installs what package.xml names: a ROS package imported but not declared is missing on a
    robot that installed this one from source."""
    declared = set(re.findall(r"<(?:exec_)?depend>([\w-]+)</", (ROOT / "package.xml").read_text()))
    used = set().union(*(imported(p) for p in [*(PACKAGE / "ros").glob("*.py"), *(ROOT / "launch").glob("*.py")]))
    assert sorted((used & ROS_MODULES) - declared) == []


def test_the_module_map_lists_every_module_and_nothing_else() -> None:
    listed = set(re.findall(r"`(vidpred_ros/[\w/]+\.py)`", (ROOT / "docs" / "architecture.md").read_text()))
    modules = {str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"}
    assert sorted(modules - listed) == [], "modules missing from docs/architecture.md"
    assert sorted(listed - modules) == [], "docs/architecture.md lists modules that do not exist"


def test_nothing_points_outside_the_repository() -> None:
    outside = re.compile(r"REFERENCE (section|§)|REFERENCE\.md|\.\./shared|DESIGN\.md")
    offenders = [f"{p.relative_to(ROOT)}:{n}" for p in tracked_files() if p.suffix in (".py", ".md", ".yaml", ".txt",
                                                                                       ".srv", ".msg", ".xml", ".toml")
                 or p.name in ("CMakeLists.txt", "run")
                 for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1) if outside.search(line)]
    assert offenders == []


def test_docs_cited_in_code_exist() -> None:
    cited = {m for p in tracked_files() if p.suffix in (".py", ".md", ".srv", ".yaml") or p.name == "CMakeLists.txt"
             for m in re.findall(r"docs/[\w-]+\.md", p.read_text(errors="replace"))}
    assert cited and sorted(c for c in cited if not (ROOT / c).is_file()) == []


def test_one_version() -> None:
    package_xml = re.search(r"<version>([^<]+)</version>", (ROOT / "package.xml").read_text()).group(1)
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert package_xml == vidpred_ros.__version__
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "vidpred_ros.__version__"}


def test_no_file_over_15_mb() -> None:
    assert [p.name for p in tracked_files() if p.stat().st_size > 15 * 2**20] == []


def test_a_license_file_matches_the_package_metadata() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "<license>Apache-2.0</license>" in (ROOT / "package.xml").read_text()
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == {"text": "Apache-2.0"}
