# A KubeRay RayJob: a Ray cluster (one head pod, two sampler pods) that runs the RLlib
# trainer once and stays up until deleted, so that the run folder can be copied out.
# The image is deploy/Dockerfile's (this repository at /home/ray/drubble-gym in every
# pod). docs/cluster.md explains its use; tests/test_deploy.py checks it.
#
#   kubectl apply -f deploy/rayjob.yaml
#   kubectl logs -f job/drubble-gym-rllib
#   kubectl cp <head pod>:/home/ray/drubble-gym/runs/rllib-cluster runs/rllib-cluster
#   kubectl delete -f deploy/rayjob.yaml
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: drubble-gym-rllib
spec:
  # runs on the head pod (a shell command line; the run folder goes into the repository)
  entrypoint: >-
    cd /home/ray/drubble-gym && python -m train --backend rllib --env Drubble-v0 --address auto
    --num-env-runners 4 --num-envs-per-env-runner 8 --out runs/rllib-cluster
  shutdownAfterJobFinishes: false
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      # the head runs the driver and its learner, no env runner
      rayStartParams:
        num-cpus: "0"
      template:
        spec:
          containers:
            - name: ray-head
              image: registry.example.com/drubble-gym:0.1.0
              resources:
                requests: {cpu: "2", memory: 4Gi}
                limits: {cpu: "2", memory: 4Gi}
              ports:
                - {containerPort: 6379, name: gcs-server}
                - {containerPort: 8265, name: dashboard}
                - {containerPort: 10001, name: client}
    workerGroupSpecs:
      - groupName: samplers
        replicas: 2
        minReplicas: 2
        maxReplicas: 2
        rayStartParams:
          num-cpus: "2"
        template:
          spec:
            containers:
              - name: ray-worker
                image: registry.example.com/drubble-gym:0.1.0
                resources:
                  requests: {cpu: "2", memory: 4Gi}
                  limits: {cpu: "2", memory: 4Gi}
