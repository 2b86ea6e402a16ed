# @package _global_
particles: 15
iterations: 30
