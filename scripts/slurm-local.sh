#!/usr/bin/env bash
# A single-node Slurm on this machine (Debian's slurm-wlm with munge), for the tests of
# `anf experiment run --slurm` and for trying Slurm submission on a laptop. Idempotent:
# installs what is missing, writes /etc/slurm/slurm.conf unless someone else's is there,
# starts munged, slurmctld and slurmd unless they run, and waits until the node is idle.
# Usage: scripts/slurm-local.sh [--stop]
set -euo pipefail

say() { printf '[slurm-local] %s\n' "$*"; }
as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }
conf=/etc/slurm/slurm.conf
marker="# written by anf scripts/slurm-local.sh"

if [ "${1:-}" = "--stop" ]; then
  as_root pkill -x slurmd || true
  as_root pkill -x slurmctld || true
  exit 0
fi

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  say "installing Debian's slurm-wlm and munge"
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq slurm-wlm munge
fi

# munge: a key, then the daemon (as the munge user, as its service would).
if [ ! -s /etc/munge/munge.key ]; then
  say "creating a munge key"
  as_root mungekey --create --keyfile /etc/munge/munge.key
  as_root chown munge:munge /etc/munge/munge.key
  as_root chmod 400 /etc/munge/munge.key
fi
if ! pgrep -x munged >/dev/null; then
  say "starting munged"
  as_root mkdir -p /run/munge
  as_root chown munge:munge /run/munge
  as_root runuser -u munge -- /usr/sbin/munged
fi

host="$(hostname -s)"
cpus="$(nproc)"
memory_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
if [ -f "$conf" ] && ! grep -q "^$marker" "$conf"; then
  say "$conf exists and was not written by this script: using it as it is"
else
  as_root mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
  # No cgroups (containers often lack them): processes are tracked through /proc.
  as_root tee "$conf" >/dev/null <<EOF
$marker
ClusterName=anf-local
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=local Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
fi

if ! pgrep -x slurmctld >/dev/null; then
  say "starting slurmctld"
  as_root /usr/sbin/slurmctld
fi
if ! pgrep -x slurmd >/dev/null; then
  say "starting slurmd"
  as_root /usr/sbin/slurmd
fi

for _ in $(seq 1 60); do
  state="$(sinfo --noheader --nodes="$host" --format=%t 2>/dev/null || true)"
  case "$state" in
    idle*|mix*|alloc*) say "node $host is $state ($cpus CPUs, partition local)"; exit 0 ;;
    down*|drain*) as_root scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true ;;
  esac
  sleep 1
done
echo "slurm-local.sh: the node did not become idle within 60 s; see /var/log/slurm/*.log" >&2
sinfo >&2 || true
exit 1
