# Centralized DQN: one Q-network over the 5^n joint actions (the seed's design; up to about 6 agents).
name: dqn
