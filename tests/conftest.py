"""Shared fixtures: builds of the test configurations, compiled once per session."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
from support import CONFIGS, to_yaml

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite generated/ from examples/ instead of failing on a difference")


# The markers `slow` and `toolchain` (pyproject.toml) are given here, by test file or by test (every
# parametrization of it), so that the test files need not change for them. `slow`: what costs the
# most CPU (user + sys, the processes a test starts included), measured test by test; what is left
# (`make test-fast`, `pytest -m "not slow"`) takes under a minute of CPU. A new test file is fast until
# it is listed here: when the fast set grows past a minute, `pytest -m "not slow" --durations=40` names
# what to list. `toolchain`: needs more than the C compiler (the Cortex-M cross compiler and QEMU,
# cppcheck, cmake); such a test skips, naming what to install, when it is missing. Every toolchain test
# is slow too, so the fast set needs only the C compiler.
SLOW_FILES = frozenset({
    "test_casadi_peer.py", "test_cli_eval.py", "test_compiled_loop.py", "test_daq.py", "test_derivatives.py",
    "test_design.py", "test_fmu.py", "test_fmu_cosim.py", "test_fmu_hardening.py", "test_fuzz.py",
    "test_golden.py", "test_identify_bias.py", "test_identify_rigs.py", "test_identify_roundtrip.py",
    "test_identify_trust.py", "test_loop_valve_step.py", "test_mcu.py", "test_runtime_misra.py",
    "test_sim_batch.py", "test_sim_pid.py", "test_sim_plant.py", "test_sim_study.py", "test_sim_theorem.py",
    "test_sim_user.py", "test_sim_valve_step.py", "test_sweep.py", "test_sweep_dask.py",
    "test_sweep_replay.py", "test_sweep_tune.py", "test_valve_step_derivation.py",
    "test_valve_step_vs_reference.py", "test_eval_states.py", "test_tune_runtime_gains.py", "test_feasibility.py",
    "test_sim_figures.py", "test_sweep_figures.py", "test_valve_step_reference_selfcheck.py", "test_rigcheck.py",
})
SLOW_TESTS = frozenset({
    "test_velocity_cutoff.py::test_with_the_observer_the_valve_step_holds_40_degrees_on_the_second_order_valve_at_higher_gains",
    "test_bad_input.py::test_the_arcgen_command_rejects_a_malformed_model_file_cleanly",
    "test_bad_input.py::test_a_model_file_name_is_never_code_in_the_generated_files",
    "test_bad_input.py::test_a_missing_model_file_is_one_line_and_changes_nothing",
    "test_backend_protocol.py::test_a_backend_registered_in_one_line_is_built_and_listed_in_the_manifest",
    "test_c_backend.py::test_batch_shim_compiles_clean_and_exports_only_its_entry_point",
    "test_c_backend.py::test_c_compiles_clean_under_strict_flags",
    "test_c_backend.py::test_exported_symbols_are_prefixed_and_only_libm_is_needed",
    "test_c_backend.py::test_float_build_uses_float_functions_and_literals_only",
    "test_c_backend.py::test_float_build_xv_is_within_10_mV_of_the_double_reference",
    "test_freeze_adaptation.py::test_a_saturating_step_keeps_theta_exactly_with_freeze_on_and_moves_it_with_freeze_off",
    "test_generic_interface.py::test_the_fmu_of_the_variant_validates_and_equals_the_c_step",
    "test_generic_interface.py::test_the_variant_loads_with_its_interface_from_the_ir",
    "test_generic_interface.py::test_the_variants_c_has_only_the_recorded_misra_deviations",
    "test_hand_c.py::test_c_matches_reference_on_random_points",
    "test_hardening_files.py::test_sim_out_never_writes_through_a_planted_link",
    "test_hardening_files.py::test_a_foreign_report_survives_an_out_that_names_a_folder",
    "test_hardening_files.py::test_a_report_md_arcgen_did_not_write_is_refused_before_anything_is_written",
    "test_hardening_files.py::test_a_report_folder_with_a_planted_link_or_fifo_is_refused",
    "test_hardening_files.py::test_plan_keeps_a_file_arcgen_did_not_write_and_replaces_its_own",
    "test_hardening_files.py::test_plan_refuses_a_link_planted_in_its_folder_and_writes_nothing",
    "test_hardening_files.py::test_a_scheduler_that_is_not_dask_is_one_line_within_the_connect_timeout",
    "test_hardening_files.py::test_identify_out_never_follows_links_planted_at_its_temp_names_and_replaces_its_own_report",
    "test_hardening_files.py::test_identify_refuses_an_out_that_is_a_link_and_writes_nothing",
    "test_hardening_files.py::test_plan_refuses_a_fifo_in_its_folder_without_blocking",
    "test_hardening_files.py::test_tune_never_follows_a_link_or_blocks_on_a_fifo_planted_at_its_temp_names",
    "test_hardening_files.py::test_sweep_refuses_a_foreign_or_planted_file_in_its_folder_before_it_runs",
    "test_hardening_runtime.py::test_a_fifo_planted_at_a_build_file_is_refused_not_waited_on",
    "test_hardening_runtime.py::test_a_fifo_planted_at_a_cache_entry_is_refused_not_waited_on",
    "test_hardening_runtime.py::test_a_manifest_with_shortened_inputs_is_refused_before_any_step_runs",
    "test_identify_inputs.py::test_a_given_value_is_not_asked_of_the_logs",
    "test_identify_inputs.py::test_measured_supply_pressure_replaces_the_model_files",
    "test_identify_inputs.py::test_a_valve_bandwidth_the_model_file_gives_is_kept_and_not_written_again",
    "test_identify_inputs.py::test_log_order_and_column_order_do_not_change_what_is_read",
    "test_ir.py::test_cse_reduces_the_op_count",
    "test_ir.py::test_ir_json_round_trip_renders_the_same_files",
    "test_ir.py::test_wheel_ships_every_template_of_the_top_level_folder",
    "test_ir.py::test_installed_wheel_builds_the_example_byte_for_byte",
    "test_loopcheck.py::test_the_worst_corner_of_the_paper_gains_is_the_light_arm_and_the_build_warns",
    "test_loopcheck.py::test_margins_prints_the_whole_table",
    "test_loopcheck.py::test_lower_gains_on_a_faster_valve_pass_silently_and_a_model_without_a_valve_says_what_it_assumed",
    "test_loopcheck.py::test_a_second_order_valve_is_worse_than_a_first_order_one_at_the_same_bandwidth",
    "test_plausible.py::test_build_prints_the_warning_and_builds",
    "test_runtime_trust.py::test_an_empty_or_corrupt_cache_entry_is_compiled_again",
    "test_sim_sensors.py::test_default_cutoff_has_the_least_open_loop_velocity_error_on_the_fast_move",
    "test_sim_trajectory.py::test_a_test_plan_of_arcgen_identify_is_a_trajectory_arcgen_sim_reads",
    "test_units.py::test_si_and_other_units_generate_files_of_the_same_structure",
    "test_units.py::test_si_and_other_units_give_step_functions_that_agree_to_1e_12",
    "test_units.py::test_where_the_conversion_is_exact_both_spellings_build_identical_bytes",
    "test_valve_step_reference_selfcheck.py::test_udot_c_matches_finite_difference_along_trajectory",
    "test_valve_step_reference_selfcheck.py::test_alpha4dot_c_matches_finite_difference_along_trajectory",
})
TOOLCHAIN_FILES = frozenset({"test_mcu.py", "test_runtime_misra.py"})
TOOLCHAIN_TESTS = frozenset({
    "test_generic_interface.py::test_the_variants_c_has_only_the_recorded_misra_deviations",
    "test_fmu.py::test_the_fmus_sources_rebuild_with_fmpys_cmake_project_into_a_binary_giving_the_same_results",
})


# `-m` expressions that deselect every test of a file of SLOW_FILES: such files are not even imported
# (their imports alone, of dask, fmpy, casadi..., cost seconds), as if they were deselected.
LEAVES_SLOW_FILES_OUT = frozenset({"not slow", "not slow and not toolchain", "not toolchain and not slow"})


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    markexpr = " ".join(config.getoption("markexpr", "").split())
    if markexpr in LEAVES_SLOW_FILES_OUT and collection_path.name in SLOW_FILES:
        return True
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    seen = set()
    for item in items:
        file = item.path.name
        test = f"{file}::{getattr(item, 'originalname', item.name)}"
        seen |= {file, test}
        if file in SLOW_FILES or test in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
        if file in TOOLCHAIN_FILES or test in TOOLCHAIN_TESTS:
            item.add_marker(pytest.mark.toolchain)
    whole_suite = config.args_source == pytest.Config.ArgsSource.TESTPATHS and not (
        config.getoption("markexpr") or config.getoption("keyword"))
    if whole_suite and (stale := sorted((SLOW_FILES | SLOW_TESTS | TOOLCHAIN_FILES | TOOLCHAIN_TESTS) - seen)):
        warnings.warn(pytest.PytestWarning(f"tests/conftest.py marks tests that are not there: {stale}"))


@pytest.fixture(scope="session", autouse=True)
def _private_compile_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Compiled libraries go to a fresh cache, so every run compiles what it tests."""
    os.environ["ARCGEN_CACHE_DIR"] = str(tmp_path_factory.mktemp("arcgen-cache"))


@pytest.fixture(scope="session")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every configuration of support.CONFIGS built from a model file with units, by name."""
    out = tmp_path_factory.mktemp("builds")
    paths = {}
    for name, make in CONFIGS.items():
        model_file = out / f"{name}.yaml"
        model_file.write_text(to_yaml(make(), units=True))
        paths[name] = build(load_model(model_file), out).path
    return paths


@pytest.fixture(scope="session")
def steps(builds: dict[str, Path]):
    """(config name, backend) -> loaded step function."""
    cache = {}

    def get(name: str, backend: str) -> arcgen.StepFunction:
        if (name, backend) not in cache:
            cache[name, backend] = arcgen.load(builds[name], backend=backend)
        return cache[name, backend]

    return get
