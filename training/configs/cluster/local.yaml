# Ray cluster launcher config for machines you already have (Ray's "local" provider):
#   .venv/bin/ray up training/configs/cluster/local.yaml      # start (or update) the cluster
#   .venv/bin/comocavs sweep --address 10.0.0.5:6379          # from the head node
#   .venv/bin/ray down training/configs/cluster/local.yaml    # stop it
# Every node needs: Python 3.11, this repository at the same path, `make setup` (torch CPU wheel, SUMO via
# eclipse-sumo/libsumo, SB3, Ray) and the built net (`make net`). The sweep's --out (and the experts a gate
# drives) must be on a file system every node shares (e.g. NFS mounted at the same path), so that a trial
# retried on another node finds its checkpoint. Replace the addresses, user and key with yours.
cluster_name: comocavs
provider:
  type: local
  head_ip: 10.0.0.5
  worker_ips: [10.0.0.6, 10.0.0.7]
auth:
  ssh_user: ubuntu
  ssh_private_key: ~/.ssh/id_ed25519
min_workers: 2
max_workers: 2
setup_commands:
  - cd ~/comocavs-sumo && make setup net
head_start_ray_commands:
  - ~/comocavs-sumo/.venv/bin/ray stop
  - ~/comocavs-sumo/.venv/bin/ray start --head --port=6379 --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ~/comocavs-sumo/.venv/bin/ray stop
  - ~/comocavs-sumo/.venv/bin/ray start --address=$RAY_HEAD_IP:6379
