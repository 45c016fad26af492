# RayConfig: how `act-eval run EXP --ray [ADDRESS]` uses a Ray Core cluster (docs/scaling.md).
# Each value can be overridden on the command line: --ray ADDRESS, --actors N, --ray-set KEY=VALUE.
address: auto          # auto = the cluster this host joined (`ray start`), used only if its head
                       # has the label act-harness=1; local = a private one-machine instance for
                       # this run on 127.0.0.1; or HEAD_HOST:6379 (the head's GCS, any cluster)
actors: 2              # Ray actors, one sim/policy node pair each (in its own ROS domain)
num_cpus: 1.0          # CPUs Ray reserves per actor (its two nodes run on them)
num_gpus: 0.0          # GPUs per actor: the policy node then sees CUDA_VISIBLE_DEVICES from Ray
commit: auto           # who writes bags: driver (actors return the episode through the object
                       # store), actors (straight into a --bags folder every host shares), or
                       # auto (actors when they see the driver's bags folder, else the driver)
max_restarts: 3        # Ray restarts a dead actor (killed, its node lost) this often, anywhere
local_object_store_mb: 200   # object store of an `address: local` instance, MiB
