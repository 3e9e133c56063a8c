# CoBL-Diffusion at the paper's training budget, for a GPU (see README "Training on a GPU or
# several"). One GPU:
#   cobl train --config configs/cobl-paper.yaml --data-dir $COBL_DATA_DIR --out runs/cobl-paper
# Several GPUs, one machine or several (train.batch_size is the global batch, split evenly):
#   torchrun --nproc_per_node 8 -m cobl train --config configs/cobl-paper.yaml --data-dir $COBL_DATA_DIR --out runs/cobl-paper
# Budget: the paper trains 500 epochs over 276 874 windows = 138.4 M samples; 135 000 steps of
# 1024 windows = 138.2 M samples (our 0.1 s windows: 96 495 for training, so about 1430 passes).
data:
  source: eth_ucy
  holdout: [students003.txt]   # the `ucy` evaluation scene is never trained on
  stride: 1                    # 0.1 s between window starts: every window of every track
  rotate: true
  dt: 0.1
  interpolation: cubic
  horizon: 80
model:
  kind: cobl
  base_channels: 32            # Diffuser's TemporalUnet (the authors' base): dim 32, dim_mults (1, 2, 4, 8)
  channel_mults: [1, 2, 4, 8]  # 80 -> 40 -> 20 -> 10 steps; 4.17 M parameters (shipped cobl.yaml: 1.07 M)
  kernel_size: 5
  embed_dim: 64
  groups: 8
  state_condition: true
  goal_embedding: true
diffusion:
  n_steps: 100
  schedule: cosine
  temporal_weighting: true     # V: v linear 0.5 -> 1 (paper Eq. 19)
  v_start: 0.5
  v_end: 1.0
  traj_loss_weight: 1.0
  traj_loss_snr_weighting: true
train:
  steps: 135000
  batch_size: 1024             # global: under torchrun each of N processes trains on 1024 / N
  lr: 2.0e-5                   # paper
  betas: [0.9, 0.999]          # paper
  ema_decay: 0.995
  ema_start: 2000
  grad_clip: 1.0
  val_fraction: 0.05
  val_every: 5000
  checkpoint_every: 5000
  log_every: 100
  seed: 0
  device: auto                 # CUDA when present (each torchrun process on cuda:LOCAL_RANK)
  num_threads: 0
  precision: bf16              # autocast on CUDA (fp16 on GPUs without bf16); the CPU trains in fp32
