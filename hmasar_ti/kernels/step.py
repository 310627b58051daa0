"""One environment step of docs/rules.md §World in one launch: the rules of the other kernel files composed per
environment, with the auto-reset and the observation, for a configuration fixed at compile time.

The separate kernels (movement.move_agents, targets.walk_targets, visibility.view_terms, ...) take
8-12 launches and about 70 tensor arguments per step, and a host read of `done` decides whether the
reset launches run. Here the rules run in the order (agents move, targets walk, views against
the old map, refresh, detection and spawn, repeat term, reward, episode end), the finished
environments take the next episode indices in index order (a serial pass: the only step that
couples environments) and restart masked on the device, and the observation is written. Sizes
(agents, targets, map height and width, history ring, disc rows) are template arguments, so loops
have constant bounds and index arithmetic constant strides.
The results are those of the separate kernels, bit for bit (tests/test_step.py against
tests/reference_step.py). With `restart_finished` = 0 a finished environment is held as it ended:
no new episode index, no restart, its observation that of the ended episode.
"""
import taichi as ti

from .common import F32_2, I8_3, I32_1, I32_2, I32_3, I32_4, U8_2, U8_3, copied_in, map_of
from .episode import place_alpha_targets, place_alpha_targets_env, start_env
from .movement import move_env
from .observation import F32_FLAT, I8_MAP, I32_MAP, write_env_observation, write_marks_n, write_observation, write_row
from .paths import repeat_term_of
from .reward import reward_of
from .targets import detect_env, walk_target
from .timestamps import refresh_env
from .visibility import view_agent

I64_1 = ti.types.ndarray(dtype=ti.i64, ndim=1)


@ti.func
def view_env(maps: ti.template(), m: ti.i32, known: ti.template(), last_seen: ti.template(), episode: ti.template(),
             step: ti.template(), agent_pos: ti.template(), radius_choices: ti.template(), view_r: ti.template(),
             sight: ti.template(), new_cells: ti.template(), freshness: ti.template(), e: ti.i32, seed: ti.u32,
             inv_stale: ti.f32, num_agents: ti.template(), disc: ti.template(), num_disc: ti.template(),
             height: ti.template(), width: ti.template()):
    for a in range(num_agents):
        view_agent(maps, m, known, last_seen, episode[e], step[e], agent_pos, radius_choices, disc, view_r, sight,
                   new_cells, freshness, e, a, seed, inv_stale, num_disc, height, width)


@ti.func
def repeat_and_reward(known: ti.template(), last_seen: ti.template(), step: ti.template(), agent_pos: ti.template(),
                      history: ti.template(), repeating: ti.template(), dist: ti.template(), queue: ti.template(),
                      new_cells: ti.template(), collided: ti.template(), repeat_term: ti.template(),
                      found_by: ti.template(), freshness: ti.template(), reward: ti.template(), e: ti.i32, a: ti.i32,
                      stale_steps: ti.i32, toward: ti.i32, explore_scale: ti.f32, explore_weight: ti.f32,
                      collision_weight: ti.f32, repeat_weight: ti.f32, find_reward: ti.f32, view_weight: ti.f32,
                      view_offset: ti.f32, ring: ti.template(), height: ti.template(), width: ti.template()):
    term = 0
    if repeating[e, a]:
        # dist rows stay all -1 between calls (the search resets what it touched): no H*W clear; every
        # known cell of a SearchEnv was seen at a step >= 0, so an age of `now` cannot be beaten either
        term = repeat_term_of(known, last_seen, step[e], agent_pos, history, dist, queue, e, a, stale_steps, toward,
                              ring, height, width, True, 0)
    repeat_term[e, a] = term
    reward_of(new_cells, collided, repeat_term, found_by, freshness, reward, e, a, explore_scale, explore_weight,
              collision_weight, repeat_weight, find_reward, view_weight, view_offset)


@ti.func
def episode_end(found: ti.template(), step: ti.template(), step_limit: ti.template(), episode: ti.template(),
                collided: ti.template(), flags: ti.template(), ep_stats: ti.template(), e: ti.i32,
                num_agents: ti.template(), num_targets: ti.template(), collision_reset: ti.template()):
    """flags[:, e] = done, success, truncated; ep_stats[:, e] = steps, found, episode index where done."""
    won = found[e] >= num_targets
    cut = step[e] >= step_limit[e] and not won
    over = won or cut
    if ti.static(collision_reset):
        crashed = 0
        for a in range(num_agents):
            if collided[e, a]:
                crashed = 1
        over = over or crashed == 1
        cut = cut and crashed == 0   # a collision is a termination, even on the last step
    flags[0, e] = ti.u8(1) if over else ti.u8(0)
    flags[1, e] = ti.u8(1) if won else ti.u8(0)
    flags[2, e] = ti.u8(1) if cut else ti.u8(0)
    if over:
        ep_stats[0, e] = step[e]
        ep_stats[1, e] = found[e]
        ep_stats[2, e] = episode[e]


@ti.func
def restart(maps: ti.template(), map_start: ti.template(), free_count: ti.template(), radius_choices: ti.template(),
            disc: ti.template(), known: ti.template(), last_seen: ti.template(), episode: ti.template(),
            step: ti.template(), found: ti.template(), spawned: ti.template(), step_limit: ti.template(),
            known_free: ti.template(), agent_pos: ti.template(), history: ti.template(), target_pos: ti.template(),
            view_r: ti.template(), sight: ti.template(),
            new_cells: ti.template(), freshness: ti.template(), final_obs: ti.template(), e: ti.i32, seed: ti.u32,
            start_radius: ti.f32, limit_lo: ti.i32, limit_hi: ti.i32, inv_stale: ti.f32,
            restart_finished: ti.i32, num_agents: ti.template(), num_targets: ti.template(), height: ti.template(),
            width: ti.template(), ring: ti.template(), num_disc: ti.template(), alpha: ti.template(),
            keep_final: ti.template()):
    """The finished environment e: its final observation, then (unless held) SearchEnv._start, episode[e]
    being the new one."""
    if ti.static(keep_final):
        for r in range(height):
            write_row(final_obs, known, last_seen, e, r, step[e], inv_stale, num_agents, height, width)
        write_marks_n(final_obs, history, agent_pos, e, step[e], num_agents, ring, height, width, False)
    if restart_finished:
        restart_env(maps, map_start, free_count, radius_choices, disc, known, last_seen, episode, step, found, spawned,
                    step_limit, known_free, agent_pos, history, target_pos, view_r, sight, new_cells, freshness, e,
                    seed, start_radius, limit_lo, limit_hi, inv_stale, num_agents, num_targets,
                    height, width, num_disc, alpha)


@ti.func
def restart_env(maps: ti.template(), map_start: ti.template(), free_count: ti.template(),
                radius_choices: ti.template(), disc: ti.template(), known: ti.template(), last_seen: ti.template(),
                episode: ti.template(), step: ti.template(), found: ti.template(), spawned: ti.template(),
                step_limit: ti.template(), known_free: ti.template(), agent_pos: ti.template(),
                history: ti.template(), target_pos: ti.template(), view_r: ti.template(), sight: ti.template(),
                new_cells: ti.template(), freshness: ti.template(), e: ti.i32, seed: ti.u32, start_radius: ti.f32,
                limit_lo: ti.i32, limit_hi: ti.i32, inv_stale: ti.f32,
                num_agents: ti.template(), num_targets: ti.template(), height: ti.template(), width: ti.template(),
                num_disc: ti.template(), alpha: ti.template()):
    """SearchEnv._start for environment e, whose episode[e] is the new episode."""
    start_env(maps, map_start, free_count, known, last_seen, episode, step, found, spawned, step_limit, known_free,
              agent_pos, history, target_pos, e, seed, start_radius, ti.static(1 if alpha else 0), limit_lo, limit_hi,
              num_targets, height, width)
    m = map_of(episode[e], maps.shape[0])
    view_env(maps, m, known, last_seen, episode, step, agent_pos, radius_choices, view_r, sight, new_cells, freshness,
             e, seed, inv_stale, num_agents, disc, num_disc, height, width)
    refresh_env(maps, m, known, last_seen, step[e], agent_pos, disc, sight, known_free, e, num_agents, num_disc)


@ti.kernel
def step_envs(maps: U8_3, map_start: I32_2, free_count: I32_1, radius_choices: I32_1, disc: I32_2,
              known: I8_3, last_seen: I32_3, known_flat: I8_MAP, last_seen_flat: I32_MAP, episode: I32_1,
              step: I32_1, found: I32_1, spawned: I32_1, step_limit: I32_1,
              known_free: I32_1, agent_pos: I32_3, history: I32_4, target_pos: I32_3, actions: I32_2,
              view_r: I32_2, sight: U8_3, collided: U8_2, repeating: U8_2, new_cells: I32_2, freshness: F32_2,
              found_by: I32_2, repeat_term: I32_2, reward: F32_2, dist: I32_3, queue: I32_3,
              flags: U8_2, ep_stats: I32_2,
              next_episode: I64_1, obs: ti.types.ndarray(ndim=1), final_obs: F32_FLAT, value_table: F32_FLAT,
              seed: ti.u32, stale_steps: ti.i32, repeat_count: ti.i32, repeat_window: ti.i32, toward: ti.i32,
              beta_spawn: ti.f32, min_explored: ti.i32, start_radius: ti.f32, exclusion_radius: ti.i32,
              limit_lo: ti.i32, limit_hi: ti.i32,
              explore_scale: ti.f32, explore_weight: ti.f32, collision_weight: ti.f32, repeat_weight: ti.f32,
              find_reward: ti.f32, view_weight: ti.f32, view_offset: ti.f32, restart_finished: ti.i32,
              num_agents: ti.template(), num_targets: ti.template(), height: ti.template(), width: ti.template(),
              ring: ti.template(), num_disc: ti.template(), alpha: ti.template(), collision_reset: ti.template(),
              keep_final: ti.template(), flat_maps: ti.template(), per_env: ti.template(),
              cell_threads: ti.template()):
    """SearchEnv.step after the action check. Writes obs (and, with `keep_final`, final_obs of the
    finished environments), reward, flags (3, E) uint8 = done, success, truncated, and ep_stats (3, E)
    = the finished episodes' steps, targets found and episode index (valid where done). obs is
    env.observation_argument(obs, width, cell_threads), final_obs flat (any float32 array without
    `keep_final`: it is not touched then), value_table observation.value_table's. Every tensor
    argument is a storage of its own, no two views of one tensor, except known_flat and last_seen_flat
    with `flat_maps` (the CPU backend, which reads its arguments in place): flat views of known and
    last_seen, which the CPU structure's observation reads with constant strides (indexing the (E, H,
    W) arrays cost it a third more instructions); without `flat_maps` they are unread stand-ins. dist
    rows must be all -1 on entry and are left so. `per_env` (CPU) runs each environment's rules in one
    thread, then its restart and observation in one thread; otherwise (GPU) one loop per rule, over
    agents where the rule is per agent, and `cell_threads` writes the observation one thread per element."""
    inv_stale = 1.0 / stale_steps
    num_maps = maps.shape[0]
    if ti.static(per_env):
        for e in range(step.shape[0]):
            m = map_of(episode[e], num_maps)
            move_env(maps, m, step, agent_pos, actions, history, collided, repeating, e, repeat_count,
                     repeat_window, num_agents, ring, height, width)
            for k in range(num_targets):
                walk_target(maps, m, target_pos, e, k, episode[e], step[e], seed, height, width)
            view_env(maps, m, known, last_seen, episode, step, agent_pos, radius_choices, view_r, sight, new_cells,
                     freshness, e, seed, inv_stale, num_agents, disc, num_disc, height, width)
            refresh_env(maps, m, known, last_seen, step[e], agent_pos, disc, sight, known_free, e, num_agents, num_disc)
            detect_env(maps, m, known, last_seen, episode[e], step[e], agent_pos, view_r, target_pos, found,
                       found_by, spawned, known_free, free_count, e, seed, beta_spawn, min_explored, num_agents,
                       num_targets, height, width)
            for a in range(num_agents):
                repeat_and_reward(known, last_seen, step, agent_pos, history, repeating, dist, queue, new_cells,
                                  collided, repeat_term, found_by, freshness, reward, e, a, stale_steps, toward,
                                  explore_scale, explore_weight, collision_weight, repeat_weight, find_reward,
                                  view_weight, view_offset, ring, height, width)
            episode_end(found, step, step_limit, episode, collided, flags, ep_stats, e, num_agents, num_targets,
                        collision_reset)
    else:
        for e in range(step.shape[0]):
            move_env(maps, map_of(episode[e], num_maps), step, agent_pos, actions, history, collided, repeating, e,
                     repeat_count, repeat_window, num_agents, ring, height, width)
        for e, k in ti.ndrange(step.shape[0], num_targets):
            walk_target(maps, map_of(episode[e], num_maps), target_pos, e, k, episode[e], step[e], seed, height,
                        width)
        for e, a in ti.ndrange(step.shape[0], num_agents):
            view_agent(maps, map_of(episode[e], num_maps), known, last_seen, episode[e], step[e], agent_pos,
                       radius_choices, disc, view_r, sight, new_cells, freshness, e, a, seed, inv_stale, num_disc,
                       height, width)
        for e in range(step.shape[0]):
            m = map_of(episode[e], num_maps)
            refresh_env(maps, m, known, last_seen, step[e], agent_pos, disc, sight, known_free, e, num_agents, num_disc)
            detect_env(maps, m, known, last_seen, episode[e], step[e], agent_pos, view_r, target_pos, found,
                       found_by, spawned, known_free, free_count, e, seed, beta_spawn, min_explored, num_agents,
                       num_targets, height, width)
        for e, a in ti.ndrange(step.shape[0], num_agents):
            repeat_and_reward(known, last_seen, step, agent_pos, history, repeating, dist, queue, new_cells,
                              collided, repeat_term, found_by, freshness, reward, e, a, stale_steps, toward,
                              explore_scale, explore_weight, collision_weight, repeat_weight, find_reward,
                              view_weight, view_offset, ring, height, width)
        for e in range(step.shape[0]):
            episode_end(found, step, step_limit, episode, collided, flags, ep_stats, e, num_agents, num_targets,
                        collision_reset)
    # finished environments take the next unused episode indices, in index order
    ti.loop_config(serialize=True)
    for e in range(step.shape[0]):
        if e == 0:
            # written for the finished environments only, never read
            copied_in(ep_stats)
            copied_in(final_obs)
        if flags[0, e] and restart_finished:
            episode[e] = ti.cast(next_episode[0], ti.i32)
            next_episode[0] = next_episode[0] + 1
    # the auto-reset, masked (no host read of `done` decides whether it runs), and the observation: on the
    # CPU in the same thread as its environment's restart, on a GPU one thread per element afterwards
    for e in range(step.shape[0]):
        if flags[0, e]:
            restart(maps, map_start, free_count, radius_choices, disc, known, last_seen, episode, step, found,
                    spawned, step_limit, known_free, agent_pos, history, target_pos, view_r, sight, new_cells,
                    freshness, final_obs, e, seed, start_radius, limit_lo, limit_hi, inv_stale,
                    restart_finished, num_agents, num_targets, height, width, ring, num_disc, alpha, keep_final)
            if ti.static(alpha and per_env):
                if restart_finished:
                    place_alpha_targets_env(maps, episode, agent_pos, target_pos, queue, e, seed, exclusion_radius)
        if ti.static(per_env):
            # known_flat and last_seen_flat are flat views of known and last_seen (the CPU reads them in
            # place): constant strides make the observation's reads cheaper than (E, H, W) indexing
            write_env_observation(obs, ti.static(known_flat if flat_maps else known),
                                  ti.static(last_seen_flat if flat_maps else last_seen), value_table, step, agent_pos,
                                  history, e, stale_steps, inv_stale, num_agents, height, width, ring)
    if ti.static(alpha and not per_env):
        # the restarted environments' targets; the observation does not show them, so it may come before
        place_alpha_targets(maps, episode, agent_pos, target_pos, queue, flags, restart_finished, seed,
                            exclusion_radius)
    if ti.static(not per_env):
        write_observation(obs, known, last_seen, value_table, step, agent_pos, history, stale_steps, inv_stale,
                          num_agents, height, width, ring, cell_threads)
