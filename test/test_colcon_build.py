"""The package builds with colcon into a ROS 2 install space where `ros2 run` finds it.

`ros2 run PKG EXE` looks the package up in the ament index (the marker
``share/ament_index/resource_index/packages/PKG`` under a prefix on
``AMENT_PREFIX_PATH``) and runs ``<prefix>/lib/PKG/EXE``.  This test builds
the checkout with colcon (colcon-core + colcon-ros from PyPI) into a temporary
install space and checks exactly those places, then runs the installed CLI
from the install space alone.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

# A colcon build into a ROS install space, then ROS tools on it.
pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "invariant_recognition"
COLCON = Path(sys.executable).with_name("colcon")


def _console_scripts() -> list[str]:
    """Executable names declared in setup.py's CONSOLE_SCRIPTS (read, not run)."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "CONSOLE_SCRIPTS" for t in node.targets):
            return [ast.literal_eval(elt).split("=")[0].strip() for elt in node.value.elts]
    raise AssertionError("setup.py has no CONSOLE_SCRIPTS list")


@pytest.fixture(scope="module")
def install_space(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not COLCON.exists():
        pytest.fail(f"colcon is not installed next to {sys.executable} (requirements/test.txt)")
    work = tmp_path_factory.mktemp("colcon_ws")
    src = work / "src" / PACKAGE
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(".venv*", ".git", "build", "install", "log", "__pycache__", "*.egg-info", ".pytest_cache",
                                      "*.so"),  # the kernel is built by colcon, not copied
    )
    result = subprocess.run(
        [str(COLCON), "build", "--base-paths", "src", "--build-base", "build", "--install-base", "install"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, f"colcon build failed:\n{result.stdout}\n{result.stderr}"
    log = (work / "log" / "latest_build" / "logger_all.log").read_text()
    assert f"with type 'ros.ament_python' and name '{PACKAGE}'" in log
    return work / "install" / PACKAGE


def test_ament_index_marker_and_manifest(install_space: Path) -> None:
    assert (install_space / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (install_space / "share" / PACKAGE / "package.xml").is_file()


def test_executables_land_where_ros2_run_looks(install_space: Path) -> None:
    names = _console_scripts()
    assert "invariant-recognition" in names
    for name in names:
        exe = install_space / "lib" / PACKAGE / name
        assert exe.is_file(), f"{exe} missing: ros2 run {PACKAGE} {name} would fail"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"


def test_ament_index_resolves_the_install_prefix(install_space: Path) -> None:
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install_space))
    code = f"from ament_index_python.packages import get_package_prefix; print(get_package_prefix({PACKAGE!r}))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == install_space


def test_installed_cli_runs_from_the_install_space(install_space: Path) -> None:
    site = next((install_space / "lib").glob("python3.*/site-packages"))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install_space), PYTHONPATH=str(site))
    exe = install_space / "lib" / PACKAGE / "invariant-recognition"
    out = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "invariant-recognition" in out.stdout
    where = subprocess.run(
        [sys.executable, "-c", "import invariant_recognition, msg_adapters; print(invariant_recognition.__file__); print(msg_adapters.__file__)"],
        env=env, capture_output=True, text=True, timeout=60, cwd=install_space,
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site), f"imported {line}, not the installed copy in {site}"


def test_the_compiled_kernel_is_built_into_the_install_space(install_space: Path) -> None:
    site = next((install_space / "lib").glob("python3.*/site-packages"))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install_space), PYTHONPATH=str(site))
    code = ("from invariant_recognition import _conic_kernel; from invariant_recognition.detection import fitting; "
            "print(fitting.kernel_available(), _conic_kernel.__file__)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60,
                         cwd=install_space)
    assert out.returncode == 0, out.stderr
    found, path = out.stdout.split()
    assert found == "True" and Path(path).is_relative_to(site)
    assert "kernel not importable" not in out.stderr


def test_the_fastdds_profile_is_installed_beside_the_code_and_in_share(install_space: Path) -> None:
    site = next((install_space / "lib").glob("python3.*/site-packages"))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install_space), PYTHONPATH=str(site))
    code = "from invariant_recognition.launcher import FASTDDS_PROFILE; print(FASTDDS_PROFILE.is_file(), FASTDDS_PROFILE)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60,
                         cwd=install_space)
    assert out.returncode == 0, out.stderr
    found, path = out.stdout.split()
    assert found == "True" and Path(path).is_relative_to(site)
    assert (install_space / "share" / PACKAGE / "config" / "fastdds_profile.xml").is_file()


def test_the_launch_files_and_the_parameters_file_are_installed_in_share(install_space: Path) -> None:
    share = install_space / "share" / PACKAGE
    for path in sorted((ROOT / "launch").glob("*.launch.xml")):
        assert (share / "launch" / path.name).read_bytes() == path.read_bytes()
    assert (share / "config" / "params.yaml").read_bytes() == (ROOT / "config" / "params.yaml").read_bytes()


def test_colcon_test_runs_the_suite(install_space: Path) -> None:
    """``colcon test`` finds pytest as the package's test dependency and runs the tests it is given."""
    work = install_space.parents[1]
    result = subprocess.run(
        [str(COLCON), "test", "--base-paths", "src", "--build-base", "build", "--install-base", "install",
         "--pytest-args", "test/test_readme.py", "-p", "no:cacheprovider"],
        cwd=work, capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, f"colcon test failed:\n{result.stdout}\n{result.stderr}"
    report = work / "build" / PACKAGE / "pytest.xml"
    assert report.is_file(), f"colcon test ran no pytest:\n{result.stdout}"
    suite = ET.parse(report).getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    assert int(suite.get("tests")) >= 3 and int(suite.get("failures")) == 0 and int(suite.get("errors")) == 0
