#!/bin/sh
# Trainer image: the old design (commit 7ba8e8b: torch in the build stage, wheels in the context, COPY --from)
# against the new one (torch in one layer over the shared dependency layers, wheels over loopback), each
# from no cached torch layer, one after the other, same machine; emberswarm:latest and the base exist.
set -u
cd /work/main
docker rmi -f emberswarm:train >/dev/null 2>&1; docker image prune -f >/dev/null 2>&1
t0=$(date +%s)
( cd /work/old && IMAGE=emberswarm:train-old deploy/build.sh --train ) > /work/bench/build_old.log 2>&1
rc=$?
t1=$(date +%s)
echo "old_design_s $((t1 - t0)) rc $rc" > /work/bench/builds.txt
docker rmi -f emberswarm:train-old >/dev/null 2>&1; docker image prune -f >/dev/null 2>&1
t2=$(date +%s)
deploy/build.sh --train > /work/bench/build_new.log 2>&1
rc=$?
t3=$(date +%s)
echo "new_design_s $((t3 - t2)) rc $rc" >> /work/bench/builds.txt
docker image ls emberswarm >> /work/bench/builds.txt
echo done >> /work/bench/builds.txt
