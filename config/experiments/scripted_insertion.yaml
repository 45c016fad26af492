# The scripted waypoint policy through the whole harness: a sanity check of the sim node, the
# policy-node contract, recording and scoring. Its success should match the scripted demos'
# keep rate (REFERENCE: ~100% on Insertion).
name: scripted_insertion
task: insertion
pose_suite: config/poses/insertion_50.yaml
pose_indices: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
sim_config: config/sim_cpu.yaml
record_images: every_k        # all | every_k | none; a sha256 of every frame is always kept
record_every_k: 20
arms:
  - name: scripted
    policy: scripted
    seeds: [0]
