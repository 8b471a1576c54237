# ETH/UCY leave-one-out with the CPU recipe of configs/sdd-cpu.yaml (chosen by the SDD recipe
# study on its validation split, docs/study/RECIPE_STUDY.md): the model of ethucy-fast.yaml, trained
# with warm-up + cosine lr and an EMA of the weights, k-means codebook initialisation and
# dead-codeword re-seeding, the authors' schedules (lambda_xi held at 0 for 30%, L2 loss,
# VQ-weight ramp), 2.5x ethucy-fast's epochs; stage 2 with the same cosine lr + EMA and 2x the
# epochs. Choose the held-out scene with data.dataset=ethucy:<scene>. Not in the paper.
data:
  dataset: ethucy:eth
model:
  codebook: low_rank
  rank: 8
  scale: 2.0
  codebook_init: kmeans
  reseed_dead: true
  lambda_hold: 0.3
  recon_loss: l2
  vq_warmup: 0.05
train:
  epochs: 40
  batch_size: 32
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  rotation_deg: 180.0
  val_every: 4
  threads: 1
  out_dir: runs/ethucy-cpu
prior:
  layers: 1
  epochs: 20
  batch_size: 32
  lr: 0.001
  lr_schedule: cosine
  warmup: 0.02
  ema: 0.999
  val_every: 2
  sample_steps: 10
