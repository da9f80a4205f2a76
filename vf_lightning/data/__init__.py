"""vf_lightning.data: unsupervised play data (paper §3 and §5; DESIGN.md §5).

* :mod:`vf_lightning.data.collect`: ``python -m vf_lightning collect`` and
  :func:`~vf_lightning.data.collect.collect` (a registered sampler acting in the tabletop,
  parallel workers, per-trajectory seeds, shard split over machines, resume);
* :mod:`vf_lightning.data.store`: HDF5 shards and ``manifest.json`` (atomic publish,
  sha256 checksums, corrupt-shard detection);
* :mod:`vf_lightning.data.datamodule`: :class:`~vf_lightning.data.datamodule.PlayDataModule`,
  batches ``images [B, T, V, C, H, W]`` float in [0, 1], ``actions [B, T-1, A]``,
  ``states [B, T, S]``, collected on first use when the data set is missing.
"""
