# NBA (LED's benchmark layout) with the authors' settings. Use data.dataset=nba-cle for the
# small real Cleveland set that is present (its numbers are not comparable to LED's tables).
data:
  dataset: nba
model:
  codebook: low_rank
  decoder_context: false  # the paper's decoder G(z_q, Z_q) does not cross-attend to the past
  rank: 8
  scale: 5.0
train:
  epochs: 700
  batch_size: 64
  lr: 0.0005
  betas: [0.5, 0.9]
  # multistep decay x0.6 at epochs 500 / 600 / 650 of 700 (fractions of training)
  lr_milestones: [0.7142857, 0.8571429, 0.9285714]
  lr_gamma: 0.6
  rotation_deg: 180.0
  val_every: 10
  out_dir: runs/nba
prior:
  layers: 1
  aux_weight: 0.001
  adaptive_aux: true
  rotation_deg: 5.0
  epochs: 1000
  batch_size: 64
  val_every: 10
