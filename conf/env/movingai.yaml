# MovingAI empty-8-8: each episode draws a scenario file and env.num_agents distinct agents of
# it (training part of the draws; evaluation uses the held-out part). Set env.map and env.scens
# for another map, env.agents=first for the benchmark's own first-n instances.
# Its training recipe: experiment=movingai.
kind: movingai
map: empty-8-8.map
scens: [empty-8-8-random-1.scen, empty-8-8-random-2.scen, empty-8-8-random-3.scen, empty-8-8-random-4.scen,
        empty-8-8-random-5.scen, empty-8-8-random-6.scen, empty-8-8-random-7.scen, empty-8-8-random-8.scen,
        empty-8-8-random-9.scen, empty-8-8-random-10.scen, empty-8-8-random-11.scen, empty-8-8-random-12.scen,
        empty-8-8-random-13.scen, empty-8-8-random-14.scen, empty-8-8-random-15.scen, empty-8-8-random-16.scen,
        empty-8-8-random-17.scen, empty-8-8-random-18.scen, empty-8-8-random-19.scen, empty-8-8-random-20.scen,
        empty-8-8-random-21.scen, empty-8-8-random-22.scen, empty-8-8-random-23.scen, empty-8-8-random-24.scen,
        empty-8-8-random-25.scen]
agents: random
num_agents: 2
