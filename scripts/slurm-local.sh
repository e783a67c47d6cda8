#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for trying and testing the job-array scripts on the
# engine clusters run (Debian's slurm-wlm 22.05 with munge), without systemd.
#
#   scripts/slurm-local.sh start    install slurm-wlm and munge if missing, write a one-node
#                                   configuration (this host, its real CPUs and memory), start
#                                   munged, slurmctld and slurmd in the background, wait until
#                                   the node is idle, and print the SLURM_CONF to export
#   scripts/slurm-local.sh stop     stop exactly the daemons `start` started (their pid files)
#   scripts/slurm-local.sh status   sinfo on the local cluster
#
# Everything lives in $SLURM_LOCAL_DIR (default /tmp/kitchen-sac-slurm): slurm.conf, the state,
# spool and log files, the pid files. Nothing is written to /etc. Client commands find the
# cluster through SLURM_CONF=$SLURM_LOCAL_DIR/slurm.conf (jobs inherit it). Run as root (the
# daemons run as root; munged with --force).
set -euo pipefail

dir="${SLURM_LOCAL_DIR:-/tmp/kitchen-sac-slurm}"
conf="$dir/slurm.conf"
say() { echo "slurm-local: $*" >&2; }
run_as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

install_packages() {
  local missing=()
  for package in slurm-wlm munge; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    say "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    run_as_root apt-get update -qq
    run_as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

write_config() {
  mkdir -p "$dir/state" "$dir/spool" "$dir/munge"
  local host node
  host="$(hostname -s)"
  # slurmd's own view of this machine (CPUs, sockets, cores, threads, memory), so the node is
  # never configured larger than it is (Slurm would drain it).
  node="$(slurmd -C | head -n 1)"
  cat > "$conf" <<EOF
# Written by scripts/slurm-local.sh: a one-node cluster on $host.
ClusterName=kitchen-local
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
# No cgroups, no accounting: plain processes, as in a container.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
# Time for a signalled job to checkpoint before SIGKILL (scancel, time limits).
KillWait=60
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_for_idle() {
  local deadline=$((SECONDS + 60))
  until SLURM_CONF="$conf" sinfo -h -o "%T" 2>/dev/null | grep -qE "^idle"; do
    if [ "$SECONDS" -ge "$deadline" ]; then
      say "the node did not come up idle within 60 s:"
      SLURM_CONF="$conf" sinfo 2>&1 >&2 || true
      tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
      return 1
    fi
    sleep 1
  done
}

start() {
  install_packages
  if [ -f "$dir/slurmctld.pid" ] && kill -0 "$(cat "$dir/slurmctld.pid")" 2>/dev/null; then
    say "already running (SLURM_CONF=$conf)"
    echo "export SLURM_CONF=$conf"
    return 0
  fi
  write_config
  # munged: its own socket and pid file, so a system munged (if any) is left alone.
  if [ ! -s /etc/munge/munge.key ]; then
    run_as_root mungekey --create --keyfile=/etc/munge/munge.key
  fi
  run_as_root munged --force --socket="$dir/munge/munge.socket" --pid-file="$dir/munged.pid" --log-file="$dir/munged.log" --seed-file="$dir/munge/seed"
  # Slurm's munge plugin reaches munged through this socket.
  sed -i "s|^AuthType=auth/munge|AuthType=auth/munge\nAuthInfo=socket=$dir/munge/munge.socket|" "$conf"
  SLURM_CONF="$conf" run_as_root slurmctld
  SLURM_CONF="$conf" run_as_root slurmd
  wait_for_idle
  say "cluster up: $(SLURM_CONF="$conf" sinfo -h -o '%n %c CPUs %m MB %T')"
  echo "export SLURM_CONF=$conf"
}

stop() {
  local daemon pid
  for daemon in slurmd slurmctld munged; do
    if [ -f "$dir/$daemon.pid" ]; then
      pid="$(cat "$dir/$daemon.pid")"
      if kill -0 "$pid" 2>/dev/null; then
        run_as_root kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        say "stopped $daemon ($pid)"
      fi
      rm -f "$dir/$daemon.pid"
    fi
  done
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) SLURM_CONF="$conf" sinfo ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
