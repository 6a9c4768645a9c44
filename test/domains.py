"""
DDS domain ids of the test modules (no ROS needed to import this).

Every test module that runs nodes has a domain of its own, so that a module's leftovers never
reach another's nodes; $RRRP_TEST_DOMAIN_OFFSET (0 unless set) moves all of them, so that two
runs of the suite on one machine (parallel worktrees, a benchmark beside the tests) keep apart.
Used: 41 test_node, 43 test_bag, 44 test_demo, 45 test_fuzz_node, 46 test_robust_flood,
47 test_drive_node, 48 test_setpoint_bags, 49 test_cdr, 50 test_robust_model_files,
51 test_fuzz_parameters, 52 test_ros_way, 53 test_ros_tools, 54 test_readiness,
55 test_kernel_cache, 56 test_sim_node.
"""
import os


def module_domain(default: int) -> int:
    """Return a test module's domain id: its ``default`` plus $RRRP_TEST_DOMAIN_OFFSET."""
    return default + int(os.environ.get('RRRP_TEST_DOMAIN_OFFSET', '0'))
