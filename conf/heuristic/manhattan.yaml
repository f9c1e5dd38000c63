# Seed §4.2: Manhattan distance before minus after the move.
name: manhattan
weight: 1.0
