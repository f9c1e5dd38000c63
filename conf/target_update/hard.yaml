# HardUpdate: copy the online net to the target every interval optimizer steps. The seed (§3.4)
# copies every 100 steps; 20 is tuned for the default 8 updates per batch (README, "Throughput").
name: hard
interval: 20
