"""Adapters of SearchEnv to the multi-agent RL ecosystem; each wraps the same SearchEnv, never a second simulator.

    hmasar_ti.adapters.pettingzoo   parallel_env(...): a pettingzoo.ParallelEnv over one episode at a time
    hmasar_ti.adapters.torchrl      SearchTorchRLEnv(cfg, maps, num_envs): a batched torchrl EnvBase

The modules import their frameworks (the `marl` extra: pip install -e ".[marl]") only when imported.
"""
