# @package _global_
# CIRL itself, unchanged: the reference row of the ablation tables ("Our CIRL").
