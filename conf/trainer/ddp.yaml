# Lightning's DDP: one process per device (on CPUs, gloo). Each rank streams disjoint environments.
defaults:
  - default
strategy: ddp
devices: 2
