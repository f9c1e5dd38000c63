# Potential-based shaping gamma*Phi(s') - Phi(s), Phi = -BFS distance (policy-invariant).
name: potential
weight: 1.0
