"""Fixtures and constants shared by the test files."""

from __future__ import annotations

import fcntl
import warnings

import pytest

#: The headless human-mode warning (no display here): expected, once per process.
NO_DISPLAY = r"render_mode='human': matplotlib backend .* cannot open a window"


@pytest.fixture
def one_ray_cluster_at_a_time(tmp_path_factory):
    """Waits for, then holds, a lock that the run's pytest-xdist workers share (a file in
    the run's temp folder), so that two tests never start a Ray cluster each at once: on 2
    cores two clusters and their workers beside another test would starve the tests' waits."""
    with open(tmp_path_factory.getbasetemp().parent / "ray-cluster.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        yield


@pytest.fixture
def no_warnings():
    """Every warning is an error, except the expected headless human-mode one and the one
    for PettingZoo's API tests' own dummy reset option ``{"options": 1}``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=NO_DISPLAY)
        warnings.filterwarnings("ignore", message=r"ignoring unknown reset option\(s\) \['options'\]")
        yield


#: Tests that took 2 s or more on the project's 2-core machine (``pytest --durations``):
#: marked slow here, so that ``make test`` stays under 3 minutes; CI runs them in its
#: second step (``make test-slow``). A test file may also mark its own tests slow.
SLOW_TESTS = {
    "tests/test_decentralised.py::test_decentralised_mi_reaches_the_source[fields0]",
    "tests/test_decentralised.py::test_decentralised_mi_reaches_the_source[fields1]",
    "tests/test_approach.py::test_mi_teams_beyond_the_paper_reach_the_source[7]",
    "tests/test_approach.py::test_mi_teams_beyond_the_paper_reach_the_source[10]",
    "tests/test_cli.py::test_installed_slass_script_exit_codes",
    "tests/test_compare.py::test_outputs_and_worker_count_do_not_change_results",
    "tests/test_compare.py::test_resume_after_losing_trials_gives_identical_results",
    "tests/test_compare.py::test_sigkill_mid_run_then_resume_equals_uninterrupted",
    "tests/test_compare_faults.py::test_a_full_disk_leaves_no_temp_files_exits_1_and_resumes_when_freed",
    "tests/test_compare_faults.py::test_a_second_sweep_on_the_same_out_exits_2_naming_the_running_one",
    "tests/test_compare_faults.py::test_a_worker_sigkilled_mid_trial_costs_only_that_trial",
    "tests/test_compare_faults.py::test_sigkill_of_the_sweep_leaves_no_orphaned_workers",
    "tests/test_compare_faults.py::test_two_processes_writing_the_same_files_never_collide",
    "tests/test_compare_reliability.py::test_fixed_source_and_the_default_papers_source",
    "tests/test_compare_reliability.py::test_model_paths_never_share_trial_files_and_a_replaced_model_is_rerun",
    "tests/test_compare_reliability.py::test_resume_rejects_every_bad_trial_file_by_path_and_reruns_it",
    "tests/test_gym_env.py::test_human_mode_headless_subprocess_warns_once",
    "tests/test_kernels.py::test_batched_filter_equals_single_filters_bit_for_bit[2-0.5-BatchedRBPF-RBPF]",
    "tests/test_learned_registry.py::test_slass_compare_runs_learned_trials",
    "tests/test_learned_report.py::test_bootstrap_ci_reflects_the_spread_between_seeds",
    "tests/test_learned_report.py::test_report_groups_agents_by_run_and_seed",
    "tests/test_mi_fast_paths.py::test_compiled_projection_is_the_numpy_reference",
    "tests/test_mutual_information.py::test_accuracy_against_brute_force_monte_carlo[K3-broad-close-dup]",
    "tests/test_mutual_information.py::test_accuracy_against_brute_force_monte_carlo[K3-broad-close]",
    "tests/test_mutual_information.py::test_accuracy_against_brute_force_monte_carlo[K3-broad-spread]",
    "tests/test_mutual_information.py::test_accuracy_against_brute_force_monte_carlo[K3-multimodal-near-dup]",
    "tests/test_rbpf.py::test_estimate_distribution_on_fixed_data",
    "tests/test_rbpf.py::test_statistical_agreement_with_reference[K1-paper-30x30]",
    "tests/test_rbpf.py::test_statistical_agreement_with_reference[K2-30x30]",
    "tests/test_robustness.py::test_same_seed_bit_identical_in_process_and_across_processes[gym_k1_rbpf]",
    "tests/test_train.py::test_smoke_run_writes_model_metadata_checkpoints_and_eval[train.sac_central-central]",
    "tests/test_train_resume.py::test_resume_continues_the_checkpointed_weights_optimiser_and_history[train.ppo_central]",
    "tests/test_train_resume.py::test_resume_continues_the_checkpointed_weights_optimiser_and_history[train.sac_central]",
    "tests/test_video.py::test_record_video_writes_one_mp4_per_episode",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
