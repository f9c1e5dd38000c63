# Like manhattan with obstacle-aware BFS distances.
name: bfs
weight: 1.0
