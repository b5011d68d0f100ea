#!/usr/bin/env bash
# On the GPU machine, after gpu_session.sh: registers, local memory and store widths of
# the sampling kernels (cuda_diag.py), and Nsight Compute metrics where ncu is installed.
set -u
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
timeout 150 python3 benchmarks/cuda_diag.py --ptx /tmp/ptx_cache 2>&1 | tee "$out/diag.txt"
ncu=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
echo "ncu: ${ncu:-not installed}" | tee -a "$out/diag.txt"
if [ -n "$ncu" ]; then
    metrics=gpu__time_duration.sum,dram__throughput.avg.pct_of_peak_sustained_elapsed,sm__throughput.avg.pct_of_peak_sustained_elapsed,smsp__inst_executed.sum,sm__warps_active.avg.pct_of_peak_sustained_active,l1tex__t_requests_pipe_lsu_mem_global_op_st.sum,l1tex__t_sectors_pipe_lsu_mem_global_op_st.sum,lts__t_sectors_op_write.sum,smsp__issue_active.avg.pct_of_peak_sustained_active
    for v in nlerp:seg bezier:seg bezier-fit:seg bezier-fit:fitted bezier-fit:eager bezier-fit:pairs bezier-fit:lean; do
        echo "== $v" | tee -a "$out/diag.txt"
        timeout 60 "$ncu" --metrics $metrics -k regex:sample -c 1 \
            python3 benchmarks/cuda_diag.py --launch $v --repeats 1 2>&1 | grep -v "^==PROF==" | tail -14 | tee -a "$out/diag.txt"
    done
    # where the fitted kernel's warps wait (run 10: it issues at about 39%, bound by neither
    # memory nor occupancy): the stall reasons, beside nlerp's
    for v in bezier-fit:seg bezier-fit:lean nlerp:seg; do
        echo "== stalls $v" | tee -a "$out/diag.txt"
        timeout 90 "$ncu" --section WarpStateStats --section SchedulerStats -k regex:sample -c 1 \
            python3 benchmarks/cuda_diag.py --launch $v --repeats 1 2>&1 | grep -v "^==PROF==" | tail -40 | tee -a "$out/diag.txt"
    done
fi
