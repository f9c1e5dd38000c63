# observation=fov and a 9th channel, others_first: 1 on each other agent in the window with a lower index, a
# tie-break every agent can read (PIBT's fixed priorities), so two agents in a symmetric standoff see different
# windows. With model=comm and a per-agent algo, as fov.
name: fov_priority
