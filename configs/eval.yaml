# The paper's evaluation protocol (docs/rules.md §Metrics, paper §VI-A): 250 maps, one episode each, at most 250
# steps, collisions forbidden (the evaluation always forces env.collision: forbid), 2 agents for
# Tables I and II. The paper's separate test maps are not available: until they are, maps
# 5413..5662 of the DungeonMaps training file serve as the validation set (evaluate.py falls back
# to eval.fallback_maps, with a notice, where that file is absent).
# For Figs. 8 and 9 add the override eval.agents=[2,3,4,5].
eval:
  maps: "../shared/maps/dungeon_train.npz:5413:5663"
  fallback_maps: "generated:250:1"
  episodes: 250
  cycle_maps: false
  scenarios: [alpha, beta]
  agents: [2]
  max_steps: 250
  seed: 0
  num_envs: 250
