# SoftUpdate: Polyak averaging with rate tau after every optimizer step.
name: soft
tau: 0.005
