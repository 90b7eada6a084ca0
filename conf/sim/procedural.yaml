# The procedural simulator over each episode's scene.json.
name: procedural
_target_: dbfly.sim.procedural.ProceduralSimulator
image_size: ${render_size}
speed: 1.0  # m/s, as the released loop
sample_spacing: 0.1  # m between collision-checked flight samples
ground_clearance: 0.0
color_order: rgb  # arrays handed to the policy: rgb (as rendered and as the training views) | bgr (channels reversed, as AirSim's bytes)
