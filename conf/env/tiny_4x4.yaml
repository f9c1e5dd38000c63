# A 4x4 interior (6x6 with the wall ring), 2 agents crossing: the learning smoke test's instance.
kind: ascii
rows:
  - "######"
  - "#....#"
  - "#.#..#"
  - "#....#"
  - "#....#"
  - "######"
starts: [[1, 1], [4, 4]]
goals: [[4, 4], [1, 1]]
num_agents: 2
max_steps: 32
