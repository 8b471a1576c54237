# SDD with the stage-1 recipe chosen by the recipe study on the validation split
# (docs/study/RECIPE_STUDY.md): the model of sdd-fast.yaml (the authors' size: d=64, 1 layer, C=16,
# D_r=8, rank 8), trained with batches of 32 scenes (8x the optimiser steps per epoch), linear
# warm-up + cosine lr, an EMA of the weights for validation and the best checkpoint, k-means
# codebook initialisation and dead-codeword re-seeding, and the authors' schedules (lambda_xi held
# at 0 for the first 30% of training, then ramped; L2 reconstruction loss; VQ-loss weight ramped
# over the first 5%). Stage 2 as in sdd-fast.yaml.
# The shipped `sdd` adds, as overrides: data.val_by=video (validation = held-out training videos,
# as test is other videos), train.epochs=300, scale augmentation in both stages and stage-2 scenes
# rotated by up to 180 deg (not the authors' 5), chosen on that validation (docs/study/RECIPE_STUDY.md):
# lrvq fit --config configs/sdd-cpu.yaml data.val_by=video train.epochs=300
# "train.scale_range=[0.75,1.33]" "prior.scale_range=[0.75,1.33]" prior.rotation_deg=180
# and then its stage 1 restarted three times from its own weights at the peak lr (200 epochs each), with a
# new 300-epoch prior on the third whose x0 loss is weighted 1 (docs/study/RECIPE_STUDY.md, "The shipped stage 1 restarted at
# the peak learning rate" and "The weight of the prior's auxiliary x0 loss"):
# lrvq train vqvae --init <stage 1> --config configs/sdd-cpu.yaml data.val_by=video train.epochs=200
# train.lr=1e-3 "train.scale_range=[0.75,1.33]"   (three times; 48.4 + 37.6 + 33.4 + 32.3 CPU-min of stage 1)
# lrvq train prior --vqvae <its best.safetensors> --config configs/sdd-cpu.yaml data.val_by=video
# "prior.scale_range=[0.75,1.33]" prior.rotation_deg=180 prior.aux_weight=1.0 prior.epochs=300   (20.5 CPU-min;
# 172.2 in all; docs/study/RECIPE_STUDY.md, "The shipped prior trained three times longer")
# It samples with 20 reverse steps at temperature 0.8, both chosen on validation (src/lrvq/weights/sample_steps.json,
# docs/study/BENCHMARKS.md, "Sampling temperature").
data:
  dataset: sdd
model:
  codebook: low_rank
  rank: 8
  scale: 50.0
  codebook_init: kmeans
  reseed_dead: true
  lambda_hold: 0.3
  recon_loss: l2
  vq_warmup: 0.05
train:
  epochs: 160
  batch_size: 32
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  rotation_deg: 180.0
  val_every: 5
  threads: 1
  out_dir: runs/sdd-cpu
prior:
  layers: 1
  epochs: 100
  batch_size: 256
  lr: 0.001
  val_every: 5
  sample_steps: 10
