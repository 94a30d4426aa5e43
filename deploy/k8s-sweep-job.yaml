# A ucavlink Monte Carlo campaign as a Kubernetes Indexed Job: pod i runs shard i of
# UCAVLINK_SHARD_COUNT (its index comes from JOB_COMPLETION_INDEX, set by Kubernetes for
# completionMode: Indexed); all pods write under one shared volume; the merge Job waits for a
# complete, consistent set of shards and writes the combined result to /campaign/merged.
#
#   kubectl apply -f deploy/k8s-sweep-job.yaml
#   kubectl wait --for=condition=complete job/ucavlink-sweep-merge --timeout=2h
#
# The image is built from the repository (deploy/Dockerfile):
#   docker build -f deploy/Dockerfile -t ucavlink:latest .
# Keep `completions` and UCAVLINK_SHARD_COUNT equal.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: ucavlink-campaign
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: ucavlink-sweep
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: ucavlink:latest
          imagePullPolicy: IfNotPresent
          env:
            - name: UCAVLINK_SHARD_COUNT
              value: "8"
          args:
            - sweep
            - --airframe=ucav-a,ucav-b
            - --link=paper
            - --predictor=causal
            - --seeds=1..500
            - --out=/campaign
            - --threads=2
          resources:
            requests: {cpu: "2", memory: 256Mi}
            limits: {cpu: "2", memory: 512Mi}
          volumeMounts:
            - {name: campaign, mountPath: /campaign}
      volumes:
        - name: campaign
          persistentVolumeClaim: {claimName: ucavlink-campaign}
---
# The merge refuses an incomplete set (missing or unfinished shards) and a mixed one (another
# campaign's fingerprint), so it simply retries until the shards are all there.
apiVersion: batch/v1
kind: Job
metadata:
  name: ucavlink-sweep-merge
spec:
  backoffLimit: 0
  activeDeadlineSeconds: 7200
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: ucavlink:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          args:
            - |
              until ucavlink sweep merge /campaign --out /campaign/merged 2>/tmp/err; do
                tail -n 1 /tmp/err; sleep 30
              done
          resources:
            requests: {cpu: "1", memory: 256Mi}
          volumeMounts:
            - {name: campaign, mountPath: /campaign}
      volumes:
        - name: campaign
          persistentVolumeClaim: {claimName: ucavlink-campaign}
