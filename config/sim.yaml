# SimConfig (src/act_sim_node/act_sim_node/core/config.py): the paper's image size.
task: transfer_cube          # transfer_cube | insertion
episode_length_steps: null   # null = the task's original length (400; insertion 500 if human_length)
human_length: false
cameras: [top]               # ACT trains on the top camera only
image_height_px: 480
image_width_px: 640
# Render quality decides the cost of a frame on CPU: stock (shadows on, 4x multisampling)
# ~60 ms, fast (both off) ~10 ms. true / 4 is the stock look, gym-aloha's frames bit for bit:
# config/sim_gym_aloha.yaml (docs/lerobot.md).
render_shadows: false
render_offscreen_samples: 0
image_period_steps: 1        # render (and publish) images at the control steps divisible by this only
