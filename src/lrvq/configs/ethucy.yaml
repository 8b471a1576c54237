# ETH/UCY leave-one-out (not in the paper); choose the scene with data.dataset=ethucy:<scene>.
data:
  dataset: ethucy:eth
model:
  codebook: low_rank
  rank: 8
  scale: 2.0
train:
  epochs: 100
  batch_size: 256
  rotation_deg: 180.0
  val_every: 5
  out_dir: runs/ethucy
prior:
  epochs: 100
  batch_size: 256
  val_every: 5
