# @package _global_
particles: 25
iterations: 50
