# SimConfig for CPU work: the reduced image size the `cpu` policy preset trains on.
task: transfer_cube          # transfer_cube | insertion
episode_length_steps: null   # null = the task's original length
human_length: false
cameras: [top]
image_height_px: 120
image_width_px: 160
render_shadows: false        # fast render settings (~10 ms a frame instead of ~60 ms)
render_offscreen_samples: 0
image_period_steps: 1        # render (and publish) images at the control steps divisible by this only
