# No pretraining: the run learns by RL alone.
name: none
