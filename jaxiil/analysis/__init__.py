"""Evaluation and analysis of recorded episodes: success maps, encounter statistics, action
divergences, latent probes, wrapping modes and the paper-style figures.

Everything works on `EpisodeRecords` (see `records`), whoever filled them: the simulator glue
(`rollout`, `from_run`: `--run DIR`, the only modules here that import JAX), or `synthetic` for
tests. Submodules are imported on use, so `import jaxiil.analysis` is cheap.
"""
