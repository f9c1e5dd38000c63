# The seed reward alone.
name: none
weight: 1.0
