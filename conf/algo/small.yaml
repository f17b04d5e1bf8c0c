# The CPU preset's PPO settings (env=small, the quick start): EP's (algo/paper.yaml) with the
# departures below. Each was kept for what it did to the deterministic evaluation of the
# trained teacher (forward distance and falls in 10 s against zero actions); the runs, seeds
# and figures are in docs/cpu_training.md.
defaults:
  - paper
  - _self_

max_iterations: 250     # 250 x 256 envs x 24 steps = 1.5M env steps: ~8 min at ~3,200 env steps/s on 2 cores
epochs: 2               # EP 5: the update per sample-pass costs about half a collected step here, and 5 epochs
                        # made the update 70% of the iteration (1,210 env steps/s); 2 on 256 envs reach 3,200
# EP adapts the lr to the KL; the MoE's top-k routing flips on tiny weight changes, so one
# minibatch's KL stays above 0.01 even at lr 1e-5 and the adaptive lr sat at its floor in
# 89% of the iterations.
adaptive_kl: false      # EP true: pinned at its floor by the routing flips (above)
lr: 3.0e-4              # EP 2e-4, adapted: fixed 3e-4 (1e-3 diverged) went 0.63 -> 1.03 m, falls 55 -> 48%
init_action_std: 0.5    # EP 1.0: std 1 jitters the joints so hard that the penalties clip 98% of the rewards to 0
