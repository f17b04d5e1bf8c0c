# Sparse MoE actor (paper Table I): Linear 512, Linear 256, MoE 256->256 (top 4 of 16), Linear 256.
name: moe
num_experts: 16
top_k: 4
importance_weight: 0.1
load_weight: 0.0
noisy_gating: true
noise_activation: softplus
