# SimConfig that renders the frames gym-aloha renders (and LeRobot's ALOHA hub checkpoints were
# trained and are evaluated on): its `top` observation camera, 480 x 640, the scene's stock
# visual settings (shadows with a 4096 shadow map, 4x offscreen multisampling), and LeRobot's
# AlohaEnv episode length (400). Frames are byte-identical to gym-aloha's dm_control render of
# the same state (docs/lerobot.md, "Frames like gym-aloha's"). Costly on CPU: see that section.
task: transfer_cube          # transfer_cube | insertion (override: task=insertion)
episode_length_steps: 400    # LeRobot's AlohaEnv.episode_length (gym-aloha registers 300)
human_length: false
cameras: [top]               # gym-aloha's observation camera ("pixels/top" in LeRobot)
image_height_px: 480
image_width_px: 640
render_shadows: true
render_offscreen_samples: 4
