# SDD (TrajNet split) with the authors' settings (paper Sec. 4 and ../shared/METHOD.md; their
# code for what the paper leaves out). 7000 + 3000 epochs is far beyond this 2-core machine;
# configs/sdd-fast.yaml is the budget that fits a session here.
data:
  dataset: sdd
model:
  d_model: 64
  heads: 8
  mlp_dim: 128
  dropout: 0.01
  layers: 1
  codebook: low_rank
  codebook_size: 16
  code_dim: 8
  rank: 8
  scale: 50.0
  decoder_context: false  # the paper's decoder G(z_q, Z_q) does not cross-attend to the past
train:
  epochs: 7000
  batch_size: 256
  lr: 0.0005
  betas: [0.5, 0.9]
  # multistep decay x0.6 at epochs 1500 / 3000 / 4000 of 7000 (fractions of training)
  lr_milestones: [0.2142857, 0.4285714, 0.5714286]
  lr_gamma: 0.6
  rotation_deg: 180.0
  val_every: 50
  out_dir: runs/sdd
prior:
  layers: 1
  epochs: 3000
  batch_size: 256
  lr: 0.001
  aux_weight: 0.001
  adaptive_aux: true
  rotation_deg: 5.0
  val_every: 50
