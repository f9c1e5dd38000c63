# MovingAI empty-8-8 (no walls), one instance per scenario file.
kind: movingai
map: empty-8-8.map
scens: [empty-8-8-random-1.scen, empty-8-8-random-2.scen, empty-8-8-random-3.scen, empty-8-8-random-4.scen, empty-8-8-random-5.scen]
num_agents: 2
