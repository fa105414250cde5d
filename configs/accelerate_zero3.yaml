# accelerate launch --config_file configs/accelerate_zero3.yaml -m stages.train_stage2 --params params.yaml ...
# 8 GPUs on one node, DeepSpeed ZeRO-3 (configs/deepspeed_zero3.json), bf16. See docs/scaling.md.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  deepspeed_config_file: configs/deepspeed_zero3.json
  zero3_init_flag: false
mixed_precision: bf16
machine_rank: 0
main_training_function: main
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
