# A Ray cluster of machines you already have (Ray's on-premise "local" provider) for
# `python -m train --backend rllib --address auto`; docs/cluster.md explains its use:
#
#   ray up deploy/ray-cluster.yaml          # from the repository root (file_mounts syncs ".")
#   ray exec deploy/ray-cluster.yaml "cd ~/drubble-gym && ~/drubble-venv/bin/python -m train \
#       --backend rllib --env Drubble-v0 --address auto --num-env-runners 8 \
#       --num-envs-per-env-runner 8 --out runs/rllib-cluster"
#   ray down deploy/ray-cluster.yaml
#
# Every node gets this repository at the same path (~/drubble-gym, the same ssh_user
# everywhere) and a venv with it installed; the workers import `train` and `drubble_gym`
# from there. The head node runs the driver (and with it the learner) and no env runner
# (--num-cpus=0); the workers' cores sample. `tests/test_deploy.py` validates this file
# with Ray's own cluster-config schema.
cluster_name: drubble-gym

provider:
  type: local
  head_ip: 192.0.2.10          # replace with your head machine's address
  worker_ips: [192.0.2.11]     # replace with the other machines' addresses

auth:
  ssh_user: ubuntu
  ssh_private_key: ~/.ssh/id_ed25519

# manually managed machines: all of worker_ips join, none are launched or terminated
min_workers: 1
max_workers: 1
upscaling_speed: 1.0
idle_timeout_minutes: 5

file_mounts:
  "~/drubble-gym": "."
rsync_exclude:
  - "runs/"
  - "**/__pycache__"
  - ".venv/"

setup_commands:
  - python3 -m venv ~/drubble-venv
  - ~/drubble-venv/bin/pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
  - cd ~/drubble-gym && ~/drubble-venv/bin/pip install -e ".[train,rllib]"

head_start_ray_commands:
  - ~/drubble-venv/bin/ray stop
  - ulimit -n 65536; ~/drubble-venv/bin/ray start --head --port=6379 --num-cpus=0 --autoscaling-config=~/ray_bootstrap_config.yaml

worker_start_ray_commands:
  - ~/drubble-venv/bin/ray stop
  - ulimit -n 65536; ~/drubble-venv/bin/ray start --address=$RAY_HEAD_IP:6379
