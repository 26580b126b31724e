# SLURM through submitit: python -m procrl.train -m hydra/launcher=slurm seed=0,1,2,3,4
# Set for your cluster: partition (or account/qos), and timeout_min for your budget.
defaults:
  - submitit_slurm

partition: null        # your partition, e.g. cpu
account: null          # if your cluster bills an account
qos: null
timeout_min: 60        # one default run takes ~10 min on 2 cores
cpus_per_task: 2
mem_gb: 8
nodes: 1
tasks_per_node: 1
array_parallelism: 64  # at most this many jobs at once
