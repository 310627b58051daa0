"""The step of docs/rules.md §World composed from the separate kernels of each rule, one launch per rule: the
reference that SearchEnv.step (one launch of kernels/step.step_envs) is tested against, bit for bit.

It steps a SearchEnv's own buffers, so a test can run two environments built alike, one through
`SearchEnv.step` and one through `reference_step`, and compare every tensor after each step. A
host read of `done` decides whether the reset launches run; finished environments take the next
unused episode indices in index order, as in the kernel (unless the env holds finished episodes).
"""
from __future__ import annotations

import torch

from hmasar_ti.env import SearchEnv, StepInfo
from hmasar_ti.kernels import movement, observation, paths, reward, targets


def build_observation(env: SearchEnv, out: torch.Tensor, mask: torch.Tensor, marks_all: bool) -> None:
    observation.build_observation(env.known.view(-1), env.last_seen.view(-1), env.step_count, env.agent_pos,
                                  env.history, out.view(-1), mask, env.cfg.env.stale_steps, env.map_size,
                                  env.map_size, marks_all)


def reference_step(env: SearchEnv, actions: torch.Tensor):
    """SearchEnv.step through the separate kernels; returns what SearchEnv.step returns."""
    actions = env._check_actions(actions)
    cfg, rcfg = env.cfg.env, env.cfg.reward
    # (1) agents move in index order
    movement.move_agents(env.maps, env.episode, env.step_count, env.agent_pos, actions, env.history,
                         env.collided, env.repeating, rcfg.repeat_count, rcfg.repeat_window)
    # (2) targets random-walk
    targets.walk_targets(env.maps, env.episode, env.step_count, env.target_pos, env.seed)
    # (3) views: reward terms against the old map, then the refresh
    env._view(env.all_envs)
    # (4) detection, then the beta spawn
    targets.detect_and_spawn(env.maps, env.known, env.last_seen, env.episode, env.step_count, env.agent_pos,
                             env.view_r, env.target_pos, env.found, env.found_by, env.spawned, env.known_free,
                             env.free_count, env.seed, float(cfg.beta_spawn), cfg.beta_min_explored)
    paths.repeat_terms(env.known, env.last_seen, env.step_count, env.agent_pos, env.history, env.repeating,
                       env.repeat_term, env.bfs_dist, env.bfs_queue, cfg.stale_steps, int(rcfg.repeat_sign == "toward"))
    reward.combine_reward(env.new_cells, env.collided, env.repeat_term, env.found_by, env.freshness, env.reward,
                          rcfg.explore_scale, rcfg.explore_weight, rcfg.collision_weight, rcfg.repeat_weight,
                          rcfg.find_reward, rcfg.view_weight, rcfg.view_offset)
    # episode ends
    success = env.found >= env.num_targets
    truncated = (env.step_count >= env.step_limit) & ~success
    done = success | truncated
    collided = env.collided.bool()
    if env.collision_reset:
        crashed = collided.any(1)
        done = done | crashed
        truncated = truncated & ~crashed   # a collision is a termination, even on the last step
    env.done.copy_(done)
    if bool(env.done.any()):
        env._ep_steps.copy_(env.step_count)
        env._ep_found.copy_(env.found)
        env._ep_index.copy_(env.episode)
        if env.final_obs is not None:
            build_observation(env, env.final_obs, env.done, False)
        if not env.hold_finished:
            rank = torch.cumsum(env.done, 0, dtype=torch.int64) - 1
            env.episode.copy_(torch.where(done, env.next_episode + rank, env.episode.to(torch.int64)))
            env.next_episode += rank[-1] + 1
            env._start(env.done)
    build_observation(env, env.obs, env.all_envs, True)
    info = StepInfo(env._ep_steps, env._ep_found, success, truncated, collided, env.final_obs, env._ep_index)
    return env.obs, env.reward, done, info
