# The image of deploy/rayjob.yaml: Ray's own image with this repository installed at
# /home/ray/drubble-gym (the same path in every pod). Build from the repository root:
#   docker build -f deploy/Dockerfile -t <registry>/drubble-gym:0.1.0 .
FROM rayproject/ray:2.61.0-py311-cpu
WORKDIR /home/ray/drubble-gym
COPY --chown=ray:users . .
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu \
    && pip install --no-cache-dir -e ".[train,rllib]"
# `train` is not an installed package: it is imported from the repository root
ENV PYTHONPATH=/home/ray/drubble-gym
