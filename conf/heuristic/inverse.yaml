# Seed §4.3 fine-tune: 1/(1+d_after) - 1/(1+d_before), Manhattan d.
name: inverse
weight: 1.0
