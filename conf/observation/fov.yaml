# Agent-centric (8, 2r+1, 2r+1) windows (r = env.fov_radius, default 5) plus 4 scalars per agent:
# blocks, other agents, own cost-to-go and goal, the others' distances to go and next steps, previous
# positions. The shape depends on r only: one network plays any map and any n. Per-agent algos with model=comm.
name: fov
