"""The LAMMPS runtime: MPICH loading, instances, errors as Python errors (acceptance 3).

Without the lammps module (and its MPICH) these are skipped with the reason (needs_lammps,
tests/conftest.py), except the test of what a missing module says."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from validation.lammps_engine import lammps_command
from validation.lammps_runtime import (REQUIRED_PACKAGES, LammpsError, LammpsPackageError,
                                       check_packages, find_libmpi, lammps_version, lmp_executable,
                                       load_mpi, open_lammps)


@pytest.mark.needs_lammps
def test_libmpi_is_found_inside_the_environment_not_via_ld_library_path():
    path = find_libmpi()
    assert path is not None and path.name == "libmpi.so.12"
    # the wheel's copy, under this interpreter's prefix
    assert Path(sys.prefix).resolve() in path.parents
    assert load_mpi() == path
    assert load_mpi() == path  # idempotent


@pytest.mark.needs_lammps
def test_instance_has_exceptions_and_granular():
    lmp = open_lammps()
    try:
        assert lmp.has_exceptions
        assert all(lmp.has_package(p) for p in REQUIRED_PACKAGES)
    finally:
        lmp.close()
    assert lammps_version()


@pytest.mark.needs_lammps
def test_missing_package_error_names_the_package():
    # a real instance, asked for a package this wheel does not ship
    with pytest.raises(LammpsPackageError, match="GPU"):
        open_lammps(required=("GRANULAR", "GPU"))
    with pytest.raises(LammpsPackageError) as info:
        check_packages(["MOLECULE", "KSPACE"], ("GRANULAR",))
    assert "GRANULAR" in str(info.value) and "pair_style granular" in str(info.value)
    check_packages(["granular"], ("GRANULAR",))  # case-insensitive, no error


@pytest.mark.needs_lammps
def test_bad_command_raises_with_the_lammps_message():
    lmp = open_lammps()
    try:
        with pytest.raises(LammpsError, match="Unknown command: frobnicate"):
            lammps_command(lmp, "frobnicate 1 2 3")
        # the instance survives a command error
        lammps_command(lmp, "units lj")
    finally:
        lmp.close()


@pytest.mark.needs_lammps
def test_error_during_a_run_surfaces_and_does_not_hang(tmp_path):
    # In a child process with a timeout: an error inside `run` (here: lost atoms) must come
    # back as a Python exception carrying the LAMMPS message, never hang or kill the process.
    script = textwrap.dedent("""
        from validation.lammps_runtime import LammpsError
        from validation.lammps_engine import lammps_command
        from validation.lammps_runtime import open_lammps
        lmp = open_lammps()
        for c in ["units lj", "atom_style sphere", "boundary f f f", "region b block 0 2 0 2 0 2",
                  "create_box 1 b", "create_atoms 1 single 1 1 1", "velocity all set 100 0 0",
                  "fix i all nve", "thermo_modify lost error"]:
            lammps_command(lmp, c)
        try:
            lammps_command(lmp, "run 100")
        except LammpsError as exc:
            print("RAISED", exc)
        lmp.close()
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert "RAISED" in out.stdout and "Lost atoms" in out.stdout


@pytest.mark.needs_lammps
def test_lmp_console_script_is_there():
    assert lmp_executable() is not None


def test_missing_lammps_module_is_a_clear_import_error(monkeypatch):
    import importlib

    from validation import lammps_runtime

    real = importlib.import_module

    def fake(name, *a, **k):
        if name == "lammps":
            raise ImportError("No module named 'lammps'")
        return real(name, *a, **k)

    monkeypatch.setattr(lammps_runtime.importlib, "import_module", fake)
    with pytest.raises(lammps_runtime.LammpsUnavailableError, match=r"tapsuite\[lammps\]"):
        lammps_runtime.open_lammps()
