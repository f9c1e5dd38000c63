# HardUpdate: copy the online net to the target every interval optimizer steps (seed §3.4).
name: hard
interval: 100
