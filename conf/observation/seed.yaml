# The seed's flat encoding (H*W values: free 1, block 2, goal 5, agent 100 + i). Every goal reads 5.
name: seed
