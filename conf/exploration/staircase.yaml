# Seed §3.3: greedy probability raised by 0.1 every every_episodes episodes.
name: staircase
eps_init: 1.0
eps_end: 0.05
every_episodes: 100
