# Issue 9's LeRobot arm of the encoder ablation: LeRobot's ACT, trained by LeRobot's own trainer
# at the cpu preset's size with and without its VAE (use_vae), three seeds each, on the same 50
# scripted Transfer Cube demos (exported with act-sim export-lerobot), served by the policy node
# from each run's final pretrained_model folder, on the same 50 shared poses. Checkpoints (not
# trained in the repository yet: ~80 min a run on the 2-core AMX CPU, docs/lerobot.md):
#   python scripts/train_lerobot.py --dataset data/transfer_cube_50_lerobot --variant V --seed K \
#       --out runs/lerobot/cpu_V_sK
#   mkdir -p zoo/lerobot_cpu_V_sK/final && cp -r runs/lerobot/cpu_V_sK/checkpoints/last/pretrained_model zoo/lerobot_cpu_V_sK/final/
# LeRobot keeps no best-validation checkpoint, so the comparable run of ours is the final one
# (encoder_ablation_cpu_final.yaml); `act-eval conditions bags/encoder_ablation_cpu_final
# bags/encoder_ablation_lerobot ...` puts the implementations side by side (docs/statistics.md).
name: encoder_ablation_lerobot
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
image_period_steps: 20     # render only the frames the chunked queries and the bags read
arms:
  - name: lerobot_with_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/lerobot_cpu_encoder_s0/final/pretrained_model, 1: zoo/lerobot_cpu_encoder_s1/final/pretrained_model, 2: zoo/lerobot_cpu_encoder_s2/final/pretrained_model}
  - name: lerobot_without_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/lerobot_cpu_no_encoder_s0/final/pretrained_model, 1: zoo/lerobot_cpu_no_encoder_s1/final/pretrained_model, 2: zoo/lerobot_cpu_no_encoder_s2/final/pretrained_model}
compare: [lerobot_with_encoder, lerobot_without_encoder]
