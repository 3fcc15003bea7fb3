# Measures the link between two hosts: depth-sized messages at 30 Hz from the
# arm PC to the GPU PC. Edit the endpoints, then run on each machine:
#   deploy run --graph configs/graphs/bus_probe.yaml --host gpu_pc --duration 20
#   deploy run --graph configs/graphs/bus_probe.yaml --host arm_pc --duration 20
# and read the latencies from runs/bus_probe_latency.npy on the GPU PC.
name: bus_probe
hosts:
  arm_pc: {listen: ["tcp/127.0.0.1:7461"]}
  gpu_pc: {listen: ["tcp/127.0.0.1:7462"], connect: ["tcp/127.0.0.1:7461"]}
nodes:
  source:
    class: deploy.probe_nodes.ProbeSource
    host: arm_pc
    rate_hz: 30
    params: {payload: depth, count: 600}
    publishes: {depth: /camera/depth}
  sink:
    class: deploy.probe_nodes.ProbeSink
    host: gpu_pc
    params: {out: runs/bus_probe_latency.npy}
    subscribes: {depth: /camera/depth}
