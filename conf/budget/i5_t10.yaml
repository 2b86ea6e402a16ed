# @package _global_
particles: 5
iterations: 10
