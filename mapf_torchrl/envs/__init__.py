"""The MAPF environment, its dynamics, rewards and instance sources."""

from .dynamics import (
    ACTION_DELTAS,
    ACTION_NAMES,
    NUM_ACTIONS,
    decode_joint_action,
    encode_joint_action,
    num_joint_actions,
    resolve_moves,
)
from .grid import Instance, bfs_distance_map, movingai_instance, read_map, read_scen, validate_instance
from .instances import InstancePool, InstanceSource, MazeInstances, RandomInstances, parse_ascii_map, seed_instance
from .mapf_env import MAPFEnv
from .pogema import (
    POGEMA_SETS,
    BenchmarkInstance,
    load_instances,
    pogema_benchmark,
    published_results,
    write_instances,
)
from .rewards import HEURISTICS, RewardConfig, get_heuristic, register_heuristic

__all__ = [
    "ACTION_DELTAS",
    "ACTION_NAMES",
    "BenchmarkInstance",
    "NUM_ACTIONS",
    "POGEMA_SETS",
    "HEURISTICS",
    "Instance",
    "InstancePool",
    "InstanceSource",
    "MAPFEnv",
    "MazeInstances",
    "RandomInstances",
    "RewardConfig",
    "bfs_distance_map",
    "decode_joint_action",
    "encode_joint_action",
    "get_heuristic",
    "load_instances",
    "movingai_instance",
    "num_joint_actions",
    "parse_ascii_map",
    "pogema_benchmark",
    "published_results",
    "read_map",
    "read_scen",
    "register_heuristic",
    "resolve_moves",
    "seed_instance",
    "validate_instance",
    "write_instances",
]
