# The whole CoRL2017 suite as conf/evaluate.yaml lists it (every condition, task, pose pair
# and weather).
