"""Pictures of evaluated episodes: an animated GIF of every step and a PNG of the final frame.

What a frame shows (one square per cell, cropped to the map's free area plus a one-cell border):

* the true map: walls dark, never-seen free cells mid grey, never-seen walls a lighter charcoal;
* the known area: known walls black, known free cells from white (seen this step, tau = 0) to
  amber (tau = 0.3, not seen for env.stale_steps steps): tau as shading;
* every agent's trail (its positions so far) as a line in its own colour, the agent as a disc;
* active targets as red discs, found targets as hollow red rings where they stood in the frame
  before (a target moves at most one cell in the step it is found);
* a header with the policy, scenario, episode, step and targets found;
* with the belief layer (`render_episodes(..., belief=True)`, `evaluate.py --render-belief`): the
  target belief of docs/rules.md §Belief (kernels/belief.py, the one the `belief` planner plans on; any policy's
  episode can be shown with it, since the belief depends only on what the team observed) as a
  violet heat map over the known free and unknown cells, shaded by the cell's share of the frame's
  largest value (square root, so that a thin spread of mass stays visible).

The evaluation records the actions of the episodes to draw; `render_episodes` replays them in a
SearchEnv of its own (an episode's course depends only on the seed, its index and its actions, so
the replay is the evaluated episode) and checks that the replay finds what the evaluation found.
The replay env keeps a finished episode's final state instead of starting the next episode, so the
last frame is exact. Files are written atomically (tmp file, then os.replace).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .env import SearchEnv


AGENT_COLOURS = ((31, 119, 180), (214, 39, 160), (44, 160, 44), (23, 190, 207), (148, 103, 189),
                 (140, 86, 75), (188, 189, 34), (30, 30, 140))
TARGET_COLOUR = (220, 30, 30)
FRESH = np.array((255, 255, 255), np.float32)
STALE = np.array((245, 180, 90), np.float32)
UNKNOWN_FREE = (150, 150, 150)
UNKNOWN_WALL = (75, 75, 75)
KNOWN_WALL = (15, 15, 15)
HEAT = np.array((110, 20, 170), np.float32)
TAU_MAX = 0.3


def _frame_state(env: SearchEnv, e: int, belief=None) -> dict:
    out = {"known": env.known[e].cpu().numpy().copy(), "last_seen": env.last_seen[e].cpu().numpy().copy(),
           "agents": env.agent_pos[e].cpu().numpy().copy(), "targets": env.target_pos[e].cpu().numpy().copy(),
           "step": int(env.step_count[e]), "found": int(env.found[e])}
    if belief is not None:
        out["belief"] = belief.belief[e].cpu().numpy().copy()
    return out


def crop_box(walls: np.ndarray, margin: int = 1) -> tuple[int, int, int, int]:
    """(r0, c0, r1, c1): the bounding box of the map's free cells plus `margin`, clamped to the grid."""
    free = np.argwhere(walls == 0)
    r0, c0 = np.maximum(free.min(0) - margin, 0)
    r1, c1 = np.minimum(free.max(0) + margin + 1, walls.shape)
    return int(r0), int(c0), int(r1), int(c1)


def draw_frame(walls: np.ndarray, state: dict, trails: list, found_at: list, title: str, cell: int,
               stale_steps: int, num_targets: int, box: tuple | None = None) -> Image.Image:
    """One frame as an RGB image (see the module docstring for the colours), cropped to `box`
    (r0, c0, r1, c1) when given."""
    r0, c0, r1, c1 = box or (0, 0) + walls.shape
    walls = walls[r0:r1, c0:c1]
    known, last_seen = state["known"][r0:r1, c0:c1], state["last_seen"][r0:r1, c0:c1]
    h, w = walls.shape
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[walls == 1] = UNKNOWN_WALL
    rgb[walls == 0] = UNKNOWN_FREE
    rgb[known == 1] = KNOWN_WALL
    free = known == 0
    tau = TAU_MAX * np.minimum(1.0, (state["step"] - last_seen).clip(0) / float(stale_steps))
    shade = FRESH[None, None, :] + (STALE - FRESH)[None, None, :] * (tau / TAU_MAX)[..., None]
    rgb[free] = shade[free].round().astype(np.uint8)
    if "belief" in state:
        bel = state["belief"][r0:r1, c0:c1]
        top = float(bel.max())
        if top > 0:
            share = 0.8 * np.sqrt(np.clip(bel / top, 0.0, 1.0))[..., None]   # the map still shows through
            rgb[:] = (rgb * (1 - share) + HEAT * share).round().astype(np.uint8)
    header = 16
    img = Image.fromarray(rgb).resize((w * cell, h * cell), Image.NEAREST)
    canvas = Image.new("RGB", (w * cell, h * cell + header), (255, 255, 255))
    canvas.paste(img, (0, header))
    d = ImageDraw.Draw(canvas)
    font = ImageFont.load_default()

    def centre(rc):
        return ((rc[1] - c0) * cell + cell / 2, (rc[0] - r0) * cell + cell / 2 + header)

    for a, trail in enumerate(trails):
        colour = AGENT_COLOURS[a % len(AGENT_COLOURS)]
        if len(trail) > 1:
            d.line([centre(p) for p in trail], fill=colour, width=max(1, cell // 3))
    rad = max(2.0, cell * 0.45)
    for rc in found_at:
        x, y = centre(rc)
        d.ellipse((x - rad, y - rad, x + rad, y + rad), outline=TARGET_COLOUR, width=max(1, cell // 4))
    for rc in state["targets"]:
        if rc[0] >= 0:
            x, y = centre(rc)
            d.ellipse((x - rad, y - rad, x + rad, y + rad), fill=TARGET_COLOUR, outline=(90, 0, 0))
    for a, rc in enumerate(state["agents"]):
        x, y = centre(rc)
        r = max(2.5, cell * 0.6)
        d.ellipse((x - r, y - r, x + r, y + r), fill=AGENT_COLOURS[a % len(AGENT_COLOURS)], outline=(0, 0, 0))
    d.text((3, 2), f"{title}  step {state['step']}  found {state['found']}/{num_targets}", fill=(0, 0, 0), font=font)
    return canvas


def _legend(img: Image.Image, num_agents: int, belief: bool = False) -> Image.Image:
    """The final-frame picture with a legend strip below."""
    items = [(AGENT_COLOURS[a % len(AGENT_COLOURS)], f"agent {a}", "disc") for a in range(num_agents)]
    if belief:
        items.append((tuple(HEAT.astype(int)), "belief (max of frame)", "box"))
    items += [(TARGET_COLOUR, "active target", "disc"), (TARGET_COLOUR, "found target", "ring"),
              (tuple(FRESH.astype(int)), "known free, tau 0", "box"), (tuple(STALE.astype(int)), "tau 0.3", "box"),
              (KNOWN_WALL, "known wall", "box"), (UNKNOWN_FREE, "unseen free", "box"),
              (UNKNOWN_WALL, "unseen wall", "box")]
    per_row = 4
    rows = (len(items) + per_row - 1) // per_row
    strip_h = 16 * rows + 6
    out = Image.new("RGB", (img.width, img.height + strip_h), (255, 255, 255))
    out.paste(img, (0, 0))
    d = ImageDraw.Draw(out)
    font = ImageFont.load_default()
    col_w = img.width // per_row
    for i, (colour, label, kind) in enumerate(items):
        x = 4 + (i % per_row) * col_w
        y = img.height + 4 + (i // per_row) * 16
        box = (x, y + 2, x + 10, y + 12)
        if kind == "disc":
            d.ellipse(box, fill=colour, outline=(0, 0, 0))
        elif kind == "ring":
            d.ellipse(box, outline=colour, width=2)
        else:
            d.rectangle(box, fill=colour, outline=(0, 0, 0))
        d.text((x + 14, y + 1), label, fill=(0, 0, 0), font=font)
    return out


def _save(img_or_frames, path: Path, **kw) -> None:
    tmp = path.with_name(path.name + ".tmp")
    if isinstance(img_or_frames, list):
        img_or_frames[0].save(tmp, format="GIF", save_all=True, append_images=img_or_frames[1:], loop=0, **kw)
    else:
        img_or_frames.save(tmp, format="PNG")
    os.replace(tmp, path)


def render_episodes(run_cfg, maps, result, count: int, out_dir: Path, gif_px: int = 420, png_px: int = 720,
                    frame_ms: int = 80, belief: bool = False) -> list[Path]:
    """Replay the first `count` episodes of an evaluation run (`result.actions`) and write
    `<policy>_<scenario>_<N>a_ep<i>.gif` and `.png` for each into out_dir; returns the paths.
    belief: draw the target-belief layer (docs/rules.md §Belief) as a heat map."""
    count = min(int(count), result.episodes)
    if count <= 0 or result.actions is None:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ev = run_cfg.eval
    # finished episodes are held as they ended: their last frame is the episode's last state
    env = SearchEnv(run_cfg, maps, count, seed=ev.seed, device=run_cfg.device, keep_final_obs=False,
                    history_len=int(run_cfg.hybrid.window), hold_finished=True)
    env.reset()
    tracker = None
    if belief:
        from .policies import TargetBelief
        tracker = TargetBelief(env)
        tracker.update(env, env.all_envs)
    walls_all = np.asarray(maps.walls)
    size = env.map_size
    walls = []
    for i in range(count):
        wmap = np.ones((size, size), np.uint8)
        src = walls_all[i % len(walls_all)]
        wmap[:src.shape[0], :src.shape[1]] = src != 0
        walls.append(wmap)
    states = [[_frame_state(env, i, tracker)] for i in range(count)]
    finished = np.zeros(count, bool)
    actions = result.actions.to(env.device)
    for t in range(int(run_cfg.env.max_steps)):
        if finished.all():
            break
        _, _, done, _ = env.step(actions[:count, t].contiguous())
        done = done.cpu().numpy()
        if tracker is not None:
            tracker.update(env, env.all_envs)
        for i in np.flatnonzero(~finished):
            states[i].append(_frame_state(env, i, tracker))
        finished |= done
    tag = f"{result.policy}_{result.scenario}_{result.agents}a".replace("+", "-")
    written = []
    for i in range(count):
        seq = states[i]
        last = seq[-1]
        if last["found"] != int(result.found[i]) or last["step"] != int(result.steps[i]):
            raise RuntimeError(f"replay of episode {i} ({tag}) found {last['found']} targets in {last['step']} "
                               f"steps; the evaluation found {int(result.found[i])} in {int(result.steps[i])}: the "
                               f"episode is not reproducible from its actions")
        title = f"{result.policy} {result.scenario} ep {i}"
        box = crop_box(walls[i])
        side = max(box[2] - box[0], box[3] - box[1])
        gif_cell, png_cell = max(4, gif_px // side), max(6, png_px // side)
        frames = []
        trails = [[] for _ in range(env.num_agents)]
        found_at: list = []
        stale = int(run_cfg.env.stale_steps)
        prev_targets = seq[0]["targets"]
        for st in seq:
            for a in range(env.num_agents):
                trails[a].append(tuple(st["agents"][a]))
            for old, new in zip(prev_targets, st["targets"]):
                if old[0] >= 0 and new[0] < 0:   # found in this step: marked where it was last drawn
                    found_at.append(tuple(old))
            prev_targets = st["targets"]
            frames.append(draw_frame(walls[i], st, trails, found_at, title, gif_cell, stale, env.num_targets, box))
        final = draw_frame(walls[i], seq[-1], trails, found_at, title, png_cell, stale, env.num_targets, box)
        gif = out_dir / f"{tag}_ep{i:04d}.gif"
        png = out_dir / f"{tag}_ep{i:04d}.png"
        frames += [frames[-1]] * 10   # hold the last frame a moment
        _save(frames, gif, duration=frame_ms)
        _save(_legend(final, env.num_agents, tracker is not None), png)
        written += [gif, png]
    return written
