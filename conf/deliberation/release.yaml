# What the released checkpoint was evaluated with: corridor and direction split in degrees.
preset: release
overrides: {}
