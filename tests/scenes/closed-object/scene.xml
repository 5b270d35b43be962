<scene version="3.0.0">

<!-- closed-object: a small object to be seen from all around (sphere rigs), made of
     built-in shapes only: a rotated diffuse cube, a rough-plastic sphere partly sunk into
     it and a small principled cube on top, inside a large diffuse sphere (no sky: a
     constant sky seen directly is exact in every sample, and the unbiasedness tests' z
     scores there would be float rounding over float rounding), lit by one area light
     above the object and a larger dim spherical light. -->

	<sensor type="perspective">
		<float name="fov" value="40"/>
		<float name="near_clip" value="0.01"/>
		<transform name="to_world">
			<lookat origin="0, 1.2, 3.4" target="0, 0, 0" up="0, 1, 0"/>
		</transform>
		<film type="hdrfilm">
			<integer name="width" value="32"/>
			<integer name="height" value="32"/>
			<!-- box, not Mitsuba's default gaussian: the tests on this scene use the box
			     filter's side estimators (unshared paths, the emitter control variate) -->
			<rfilter type="box"/>
		</film>
	</sensor>

	<shape type="sphere">
		<float name="radius" value="6"/>
		<boolean name="flip_normals" value="true"/>
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0.55, 0.6, 0.65"/>
		</bsdf>
	</shape>

	<shape type="sphere">
		<point name="center" x="-1.5" y="2.8" z="2"/>
		<float name="radius" value="0.6"/>
		<emitter type="area">
			<rgb name="radiance" value="3, 3, 3.5"/>
		</emitter>
	</shape>

	<shape type="rectangle">
		<transform name="to_world">
			<scale value="0.35"/>
			<rotate x="1" angle="90"/>
			<translate value="0.2, 2.0, 0.1"/>
		</transform>
		<emitter type="area">
			<rgb name="radiance" value="12, 11, 9"/>
		</emitter>
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0"/>
		</bsdf>
	</shape>

	<shape type="cube">
		<transform name="to_world">
			<scale value="0.45"/>
			<rotate y="1" angle="30"/>
		</transform>
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0.7, 0.45, 0.3"/>
		</bsdf>
	</shape>

	<shape type="sphere">
		<point name="center" x="0.45" y="0.15" z="0.35"/>
		<float name="radius" value="0.35"/>
		<bsdf type="roughplastic">
			<float name="alpha" value="0.25"/>
			<rgb name="diffuse_reflectance" value="0.2, 0.4, 0.7"/>
		</bsdf>
	</shape>

	<shape type="cube">
		<transform name="to_world">
			<scale value="0.15"/>
			<translate value="-0.15, 0.6, -0.1"/>
		</transform>
		<bsdf type="principled">
			<rgb name="base_color" value="0.8, 0.8, 0.3"/>
			<float name="roughness" value="0.4"/>
			<float name="metallic" value="0.5"/>
		</bsdf>
	</shape>
</scene>
