"""The C++ core builds and passes its own tests without Python (cmake -DEDMD_CXX_TESTS=ON)."""
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_cxx_engine_tests(tmp_path):
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(ROOT), "-B", str(build), "-DEDMD_CXX_TESTS=ON",
                    "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(build), "--target", "edmd_cxx_tests", "-j", "2"],
                   check=True, capture_output=True)
    out = subprocess.run(["ctest", "--output-on-failure"], cwd=build, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "100% tests passed" in out.stdout
