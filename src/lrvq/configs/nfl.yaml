# NFL with the authors' settings (rank 4, batch 32).
data:
  dataset: nfl
model:
  codebook: low_rank
  decoder_context: false  # the paper's decoder G(z_q, Z_q) does not cross-attend to the past
  rank: 4
  scale: 25.0
train:
  epochs: 700
  batch_size: 32
  lr: 0.0005
  betas: [0.5, 0.9]
  # multistep decay x0.6 at epochs 500 / 600 / 650 of 700 (fractions of training)
  lr_milestones: [0.7142857, 0.8571429, 0.9285714]
  lr_gamma: 0.6
  rotation_deg: 180.0
  val_every: 10
  out_dir: runs/nfl
prior:
  layers: 1
  aux_weight: 0.001
  adaptive_aux: true
  rotation_deg: 5.0
  epochs: 700
  batch_size: 32
  val_every: 10
